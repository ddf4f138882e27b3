"""Workflows across rooms: the motion the package recommends for a robot (a robust design,
then its stabilization, :mod:`.recommend`) and the Monte-Carlo robustness study of a
stabilized orbit (:mod:`.robustness`).

They use planning, control, the loop's description and the simulator; ``report``, the
benchmark (``perf``) and the command line use them. Nothing below imports this room.
"""
