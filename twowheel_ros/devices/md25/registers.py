"""
The MD25's register map, command codes and serial command table (the Devantech documentation).

One definition shared by the driver (`md25.py`) and the emulator
(`md25_emulator.py`), so that the two cannot drift apart.
"""

# I2C registers.
REG_SPEED1 = 0
REG_SPEED2 = 1
REG_ENC1 = 2
REG_ENC2 = 6
REG_BATTERY = 10
REG_CURRENT1 = 11
REG_CURRENT2 = 12
REG_REVISION = 13
REG_ACCEL = 14
REG_MODE = 15
REG_COMMAND = 16
NUM_REGISTERS = 17

# Values written to the command register.
CMD_RESET_ENCODERS = 0x20
CMD_REGULATION_OFF = 0x30
CMD_REGULATION_ON = 0x31
CMD_TIMEOUT_OFF = 0x32
CMD_TIMEOUT_ON = 0x33
# Written to the command register, in this order, before the new 8-bit address.
ADDRESS_SEQUENCE = (0xA0, 0xAA, 0xA5)
# The 2 s timeout commands exist from this software revision on.
TIMEOUT_MIN_REVISION = 2

# 7-bit addresses as Linux i2c-dev and smbus2 take them (0xB0..0xBE in 8-bit form).
DEFAULT_ADDRESS = 0x58
MIN_ADDRESS = 0x58
MAX_ADDRESS = 0x5F

# Serial: every command is SERIAL_SYNC, the command byte, then its data bytes.
SERIAL_SYNC = 0x00
# Serial command -> (name, data bytes that follow the command byte).
SERIAL_COMMANDS = {
    0x21: ('get_speed1', 0), 0x22: ('get_speed2', 0), 0x23: ('get_encoder1', 0),
    0x24: ('get_encoder2', 0), 0x25: ('get_encoders', 0), 0x26: ('get_volts', 0),
    0x27: ('get_current1', 0), 0x28: ('get_current2', 0), 0x29: ('get_version', 0),
    0x2A: ('get_accel', 0), 0x2B: ('get_mode', 0), 0x2C: ('get_vi', 0),
    0x31: ('set_speed1', 1), 0x32: ('set_speed2', 1), 0x33: ('set_accel', 1),
    0x34: ('set_mode', 1), 0x35: ('reset_encoders', 0), 0x36: ('regulation_off', 0),
    0x37: ('regulation_on', 0), 0x38: ('timeout_off', 0), 0x39: ('timeout_on', 0),
}
SERIAL_CODE = {name: code for code, (name, _) in SERIAL_COMMANDS.items()}
