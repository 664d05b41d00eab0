"""The linear actuator stepper board: protocol, driver, motion profile, emulator."""
