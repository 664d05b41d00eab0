"""The joint names of the vehicle, as every topic, reference file and log spells them."""

LEFT_WHEEL_JOINT = 'left_wheel_joint'
RIGHT_WHEEL_JOINT = 'right_wheel_joint'
PAYLOAD_JOINT = 'payload_joint'
BODY_PITCH_JOINT = 'body_pitch_joint'
WHEEL_JOINTS = (LEFT_WHEEL_JOINT, RIGHT_WHEEL_JOINT)
