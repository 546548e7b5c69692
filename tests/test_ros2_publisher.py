"""The study's state on ROS 2 topics, read back by a subscriber node in this process."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from ros2_support import DOMAIN_ID, require_ros, unique_namespace, wait_until

require_ros()

from robot.ros2_runtime import RosNodeThread  # noqa: E402
from sessions.events import Note  # noqa: E402
from sessions.exceptions import SessionError  # noqa: E402
from sessions.records import FrameRecord, StepRecord  # noqa: E402
from sessions.ros2_publisher import TOPICS, Ros2StudyPublisher  # noqa: E402


class Listener:
    """A node subscribed to every study topic, keeping what arrives."""

    def __init__(self, publisher: Ros2StudyPublisher) -> None:
        from rclpy.qos import QoSProfile
        from std_msgs.msg import Float64MultiArray, String, UInt8

        types = {"action": UInt8, "observation": UInt8, "prediction": Float64MultiArray}
        self.received: dict[str, list] = {name: [] for name in TOPICS}
        self._lock = threading.Lock()
        self.ros = RosNodeThread("study_listener", domain_id=DOMAIN_ID)
        for name in TOPICS:
            self.ros.node.create_subscription(types.get(name, String), publisher.topic(name),
                                              lambda message, name=name: self._keep(name, message), QoSProfile(depth=100))

    def _keep(self, name: str, message: object) -> None:
        with self._lock:
            self.received[name].append(message)


def record(step: int, action: int, observation: int) -> StepRecord:
    return StepRecord(step=step, time_s=step * 1.0, phase="imitate", robot_behaviour="Nod", person_behaviour="Talk",
                      measured_robot_behaviour="Nod", action=action, observation=observation, origin="exploration",
                      stage="exploration", exploration_probability=0.9, predicted_observation=(0.25, 0.75),
                      naive_observation=None, test="[0 1]")


def test_steps_and_gestures_arrive_on_their_topics() -> None:
    publisher = Ros2StudyPublisher(unique_namespace("study"), domain_id=DOMAIN_ID)
    listener = Listener(publisher)
    try:
        wait_until(lambda: all(p.get_subscription_count() > 0 for p in publisher._publishers.values()), 5.0,
                   "every topic to match")
        for step in range(3):
            publisher.on_event(record(step, action=step % 2, observation=1))
        frame = FrameRecord(frame_index=0, time_s=0.0, step=0, image=None, perception=type("P", (), {"label": None})(),
                            truth_label=None, robot_q_commanded=np.zeros(4), robot_q_measured=np.zeros(4))
        publisher.on_event(frame)
        publisher.publish_gesture("Nod")
        publisher.on_event(Note(0, "note", "experimenter", "ignored", 0.0, 0.0))  # other events are not published
        per_step = ("step", "action", "observation", "person_behaviour", "robot_behaviour")  # each topic arrives on its own
        wait_until(lambda: all(len(listener.received[topic]) == 3 for topic in per_step)
                   and len(listener.received["prediction"]) >= 1 and len(listener.received["gesture"]) == 2, 5.0,
                   "the messages")
        received = listener.received
        assert [m.data for m in received["action"]] == [0, 1, 0]
        assert [m.data for m in received["observation"]] == [1, 1, 1]
        assert [m.data for m in received["person_behaviour"]] == ["Talk"] * 3
        assert [m.data for m in received["robot_behaviour"]] == ["Nod"] * 3
        assert list(received["prediction"][0].data) == [0.25, 0.75]
        assert received["prediction"][0].layout.dim[0].label == "observation"
        assert [m.data for m in received["gesture"]] == ["", "Nod"]
        last = json.loads(received["step"][-1].data)
        assert last["step"] == 2 and last["test"] == "[0 1]" and last["exploration_probability"] == 0.9
        assert publisher.published_steps == 3
    finally:
        listener.ros.close()
        publisher.close()


def test_bad_values_are_refused() -> None:
    publisher = Ros2StudyPublisher(unique_namespace("bad"), domain_id=DOMAIN_ID)
    try:
        good = dict(step=0, time_s=0.0, phase="p", person_behaviour="Nod", robot_behaviour="None", action=0,
                    observation=1, predicted_observation=(0.5, 0.5))
        publisher.publish_step(**good)
        for change, message in [({"person_behaviour": "Wave"}, "person_behaviour 'Wave'"), ({"action": 2}, "action"),
                                ({"predicted_observation": (1.5, -0.5)}, "probabilities")]:
            with pytest.raises(SessionError, match=message):
                publisher.publish_step(**{**good, **change})
        with pytest.raises(SessionError, match="gesture"):
            publisher.publish_gesture("Wave")
        assert publisher.published_steps == 1
    finally:
        publisher.close()
    with pytest.raises(SessionError, match="start with '/'"):
        Ros2StudyPublisher("shadowpsr")
