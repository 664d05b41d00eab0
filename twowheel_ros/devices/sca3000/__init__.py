"""The SCA3000 SPI accelerometer: registers, driver, emulator."""
