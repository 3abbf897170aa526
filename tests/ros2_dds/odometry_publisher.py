"""Publishes nav_msgs/msg/Odometry on Eclipse Cyclone DDS (`cyclonedds`
from PyPI), as a ROS 2 odometry node would: reliable, volatile, keep last
10, XCDR1 (the representation ROS 2's rmw layers write). Message `i` has
stamp `--stamp0-ns + i·20 ms`, linear velocity (0.5·i, 0.1, 0) m/s and
angular velocity (0, 0, 0.01·i) rad/s, so the receiver can check every
field. Loopback only (`ros2_types.loopback_uri`)."""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

p = argparse.ArgumentParser()
p.add_argument("--domain", type=int, required=True)
p.add_argument("--topic", default="/odom")
p.add_argument("--count", type=int, default=150)
p.add_argument("--stamp0-ns", type=int, default=1_700_000_000_000_000_000)
args = p.parse_args()

import ros2_types as rt  # noqa: E402

os.environ["CYCLONEDDS_URI"] = rt.loopback_uri(args.domain)

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

dp = DomainParticipant(args.domain)
topic = Topic(dp, "rt" + args.topic, rt.Odometry)
writer = DataWriter(
    dp,
    topic,
    qos=Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(10),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    ),
)

zero36 = [0.0] * 36
for i in range(args.count):
    stamp = args.stamp0_ns + i * 20_000_000
    writer.write(
        rt.Odometry(
            header=rt.Header(
                stamp=rt.Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000),
                frame_id="odom",
            ),
            child_frame_id="base_link",
            pose=rt.PoseWithCovariance(
                pose=rt.Pose(
                    position=rt.Point(x=float(i), y=0.0, z=0.0),
                    orientation=rt.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                ),
                covariance=zero36,
            ),
            twist=rt.TwistWithCovariance(
                twist=rt.Twist(
                    linear=rt.Vector3(x=0.5 * i, y=0.1, z=0.0),
                    angular=rt.Vector3(x=0.0, y=0.0, z=0.01 * i),
                ),
                covariance=zero36,
            ),
        )
    )
    time.sleep(0.02)
print(f"published {args.count}")
