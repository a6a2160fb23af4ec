"""ROS 1 nodes over the tagloc core: the only package that imports rospy or message types.

Every node is a thin adapter: messages become arrays (:mod:`tagloc.ros.convert`), the core is
called, and its results become messages again. Nodes start as ``tagloc ros NODE [remaps] [_params]``.
"""
