"""The MD25 dual motor driver: registers, driver, transports, emulator."""
