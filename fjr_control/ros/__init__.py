"""The ROS side of fjr_control: with fjr_plant_sim/node.py and demo/runs.py, all the code that imports rclpy.

``controller_node`` and ``recorder_node`` are two of the three nodes (the sim is
``fjr_plant_sim.node``); ``runtime`` is how all three start, spin and stop;
``params`` declares the parameters of the one table (core/spec.py) with their
descriptors; ``wire`` turns the ROS-free wire module (fjr_control/wire.py) into
rclpy QoS profiles, message classes and stamps.
"""
