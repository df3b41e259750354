"""CiA 402 drives over CANopen (cyclic synchronous torque): lifecycle device node, emulated drive.

ROS-free core: `scaling` (drive units <-> SI), `safety` (what force may reach the drive),
`profile` (CiA 402 objects and state machine), `cia402` (the CANopen master of one drive),
`emulated_drive` (a CiA 402 drive around the site simulator). `node` is the ROS adapter.
"""
