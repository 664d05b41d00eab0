"""Device I/O adapters: each device's driver wired to messages, shared by its node and sim."""
