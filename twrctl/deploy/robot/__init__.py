"""The program that runs on the robot (ev3dev, Python 3.5, standard library only).

These files are copied to the brick as they are by ``twrctl deploy ev3``;
``twrbalance.py`` is the entry point. The host imports them too, to check a
table and settings with the same code the robot runs.
"""
