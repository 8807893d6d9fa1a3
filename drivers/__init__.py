"""Everything that touches a wire: the bench's CAN protocol and device clients, MAVLink telemetry.

Imports nothing else of the project.
"""
