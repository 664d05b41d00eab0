"""Byte links shared by the serial devices: an in-process pipe and a pty."""
