# dynamixel
