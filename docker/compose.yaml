# Bring up the twowheel_ros graph in a container (run from the repository root):
#   docker compose -f docker/compose.yaml up            # simulated graph (service sim)
#   docker compose -f docker/compose.yaml --profile robot up robot   # on the robot
# DDS stays inside the container (LOCALHOST discovery); set ROS_DOMAIN_ID to choose the
# domain. See README.md, section Docker, for the device passthrough.
services:
  sim:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: twowheel_ros:jazzy
    command: ["twowheel_bringup", "--sim"]
    environment:
      ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"
      ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    init: true
    stop_signal: SIGINT

  # The hardware graph: MD25 on I2C, SCA3000 on SPI, the stepper board on a serial port.
  # Adjust the device paths to your board (the nodes' i2c_bus, spi_bus/spi_device and
  # serial_port parameters must name the same devices). For the MD25 on its serial
  # interface instead of I2C, add its port (default /dev/ttyUSB0) and set the
  # md25_driver parameters transport: serial, serial_port: /dev/ttyUSB0.
  robot:
    profiles: ["robot"]
    image: twowheel_ros:jazzy
    command: ["twowheel_bringup"]
    environment:
      ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"
      ROS_AUTOMATIC_DISCOVERY_RANGE: "${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
    devices:
      - /dev/i2c-1:/dev/i2c-1
      - /dev/spidev0.0:/dev/spidev0.0
      - /dev/ttyACM0:/dev/ttyACM0
    init: true
    stop_signal: SIGINT
