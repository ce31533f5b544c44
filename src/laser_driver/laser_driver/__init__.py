"""Laser driver: points the laser unit at weed targets over a serial line.

ROS-free core: `protocol` (frames, checksums, streaming decoder; doc/PROTOCOL.md),
`device` (the host-side client over pyserial), `geometry` (pan/tilt and galvo pointing math),
`simulator` (a simulated unit on a pty, and the `laser-device-sim` command), `targeting`
(which target next); the lifecycle node (`node`) on top.
"""
