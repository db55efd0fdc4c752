"""The MuJoCo table-tennis cell that the ``pingpong`` env and the ``z1_gantry`` robot's sim backend share:
the scene (table, net, ball, cameras) and the Z1-on-gantry model read from ``assets/z1_gantry.xml``."""
