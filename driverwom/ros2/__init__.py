"""driverwom as a ROS 2 source: positions as ``geometry_msgs/msg/PoseWithCovarianceStamped``.

Two routes reach ROS 2 nodes without a bridge: ``rmw_zenoh`` (the Zenoh session the daemon
already has, publishing exactly as an rmw_zenoh publisher would) and DDS (``dds``, the optional
``cyclonedds`` extra). ``names`` holds the ROS naming rules and the defaults a ROS user
expects, ``message`` turns an engine ``Estimate`` into the message, ``cdr`` its wire bytes.
Each route is imported only when chosen, so a missing extra never breaks the others.
"""
