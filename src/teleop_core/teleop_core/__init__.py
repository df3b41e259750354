"""ROS-free building blocks: device parameters, control blocks, contact models, estimators, delay
models, bag I/O, the topic contract.
"""
