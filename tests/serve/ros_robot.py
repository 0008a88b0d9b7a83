"""A stand-in robot for the live ROS test, run under the robot's Python (rospy, numpy): it publishes a
scripted episode's camera, scan and AMCL pose, sends the task, and at each goal the bridge publishes it
"drives" there (the next decision's sensors) and reports move_base's SUCCEEDED, until EOS or the
script's last state. It writes the goals and the bridge's statuses to a JSON file.

    python ros_robot.py EPISODE.npz OUT.json
"""

import json
import math
import queue
import sys
import time

import numpy as np
import rospy
from actionlib_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from move_base_msgs.msg import MoveBaseActionResult
from sensor_msgs.msg import Image, LaserScan
from std_msgs.msg import String

from jaxnav.serve.ros_bridge import quaternion_from_yaw


def messages(episode, t):
    camera = episode["cameras"][t]
    image = Image(height=camera.shape[0], width=camera.shape[1], encoding="rgb8", step=camera.shape[1] * 3)
    image.data = camera.tobytes()
    ranges = episode["scans"][t]
    scan = LaserScan(angle_min=float(episode["angle_min"]), angle_increment=float(episode["angle_increment"]))
    scan.angle_max = scan.angle_min + (len(ranges) - 1) * scan.angle_increment
    scan.range_min, scan.range_max, scan.ranges = 0.05, 8.0, ranges.tolist()
    pose = PoseWithCovarianceStamped()
    pose.header.frame_id = "map"
    x, y, yaw = (float(v) for v in episode["poses"][t])
    pose.pose.pose.position.x, pose.pose.pose.position.y = x, y
    o = pose.pose.pose.orientation
    o.x, o.y, o.z, o.w = quaternion_from_yaw(yaw)
    return image, scan, pose


def main(path, out):
    episode = dict(np.load(path))
    rospy.init_node("jaxnav_test_robot")
    pubs = [
        rospy.Publisher(t, k, queue_size=1)
        for t, k in (("/camera/rgb/image_raw", Image), ("/scan", LaserScan), ("/amcl_pose", PoseWithCovarianceStamped))
    ]
    task = rospy.Publisher("/jaxnav/task", String, queue_size=1, latch=True)
    result = rospy.Publisher("/move_base/result", MoveBaseActionResult, queue_size=1)
    goals, statuses = queue.Queue(), []
    rospy.Subscriber("/move_base_simple/goal", PoseStamped, goals.put)
    rospy.Subscriber("/jaxnav/status", String, lambda m: statuses.append(json.loads(m.data)))
    t, received, sent_task = 0, [], False
    deadline = time.monotonic() + 240
    while not rospy.is_shutdown() and time.monotonic() < deadline:
        for p, m in zip(pubs, messages(episode, t), strict=True):
            p.publish(m)
        if not sent_task and all(p.get_num_connections() for p in pubs) and task.get_num_connections():
            time.sleep(0.5)
            task.publish(String(data=str(episode["prompt"])))
            sent_task = True
        if statuses and (statuses[-1].get("choice") == "EOS" or "error" in statuses[-1]):
            break
        try:
            goal = goals.get(timeout=0.05)
        except queue.Empty:
            continue
        q = goal.pose.orientation
        received.append([goal.pose.position.x, goal.pose.position.y, 2 * math.atan2(q.z, q.w), goal.header.frame_id])
        if len(received) == len(episode["poses"]):
            break  # the script has no state beyond this goal
        time.sleep(0.3)  # driving: the old state's messages drain before the new state is published
        t += 1
        done = MoveBaseActionResult()
        done.status.status = GoalStatus.SUCCEEDED
        result.publish(done)
    time.sleep(0.5)
    with open(out, "w") as f:
        json.dump({"goals": received, "statuses": statuses}, f)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
