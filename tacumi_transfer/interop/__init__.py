"""Real recordings in, datasets out: the formats other tools speak.

In: ROS bags through a topic map (:mod:`.rosbag`, :mod:`.topic_map`, :mod:`.ros_messages`; the
``[ros]`` extra) and UMI zarr replay buffers (:mod:`.umi`; ``[umi]``). Out: ROS 2 MCAP
(:mod:`.mcap`; ``[ros]``), rerun recordings (:mod:`.rerun_export`; ``[rerun]``) and LeRobot v3
datasets (:mod:`.lerobot`; ``[lerobot]``). Each module imports its library only when called, through
:func:`tacumi_transfer._extras.require`, so the core install works without any of them.
"""
