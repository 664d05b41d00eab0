"""Device drivers behind injected buses, with an emulator per device."""
