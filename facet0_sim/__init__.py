"""The MuJoCo cell that stands in for the hardware: robot, task fixtures, sensors, devices, judge, expert."""
