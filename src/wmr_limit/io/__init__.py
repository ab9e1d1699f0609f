"""Log readers and writers behind one small interface (see :mod:`wmr_limit.io.base`).

:func:`wmr_limit.io.detect.open_log` picks the reader by content: CSV
(:mod:`~wmr_limit.io.csv_log`), MCAP with JSON channels (:mod:`~wmr_limit.io.mcap_json`),
ROS 2 MCAP or rosbag2 folders (:mod:`~wmr_limit.io.mcap_ros2`), rosbag2 sqlite3 bags, ``.db3``
files and ROS 1 bags (:mod:`~wmr_limit.io.rosbag`, through rosbags).  The reader holds its file
open until it is closed; use it as a context manager::

    with open_log(path, robot) as log:
        for sample in log.samples():
            ...

Writers are in :mod:`~wmr_limit.io.writers`; robot files from a URDF or PathPlanner's
settings.json in :mod:`~wmr_limit.io.robot_import`.  The submodules are imported on demand (the
MCAP ones pull in the mcap packages).
"""

from __future__ import annotations
