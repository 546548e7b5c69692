"""The study's state on ROS 2 topics (``--ros-publish``), so a lab's ``ros2 bag`` records it beside its data.

Topics under ``namespace`` (default ``/shadowpsr``), all ``std_msgs``, reliable, depth 100:

| topic | type | what |
|---|---|---|
| ``gesture`` | String | the recognised gesture of each frame ("Nod", "Talk", "None"; "" when no hand is seen) |
| ``person_behaviour`` | String | Y_t, the person's behaviour of the step (paper III-B) |
| ``robot_behaviour`` | String | X_t, what the robot was commanded this step |
| ``action`` | UInt8 | A_t = 0 if X_t == Y_{t-1} else 1 |
| ``observation`` | UInt8 | O_t = 0 if Y_t == X_t else 1 |
| ``prediction`` | Float64MultiArray | Pr(O_t = o \\| h, A_t) for o = 0, 1: the PSR's one-step prediction before O_t was seen (dimension label "observation") |
| ``step`` | String | the whole step as one JSON object (the above plus step, time_s, phase, origin, stage, exploration_probability, test) |

The publisher takes plain values (``publish_step``) or anything with the fields of
sessions.records.StepRecord (``publish_record``), and ``on_event`` subscribes it to a
session's event stream (``session.events.subscribe(publisher.on_event)``: FrameRecord ->
gesture, StepRecord -> step; other events are not published). Nothing imports ``rclpy``
until a publisher is made.
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Sequence

from robot.ros2_runtime import RosNodeThread, import_rclpy
from sessions.exceptions import SessionError
from sessions.events import Event
from sessions.records import BEHAVIOURS, FrameRecord, StepRecord

DEFAULT_NAMESPACE = "/shadowpsr"
TOPICS = ("gesture", "person_behaviour", "robot_behaviour", "action", "observation", "prediction", "step")


class Ros2StudyPublisher:
    """Publishes each frame's gesture and each step's coding and prediction (see the module docstring).

    Publishing is thread-safe and never blocks on subscribers; ``close()`` stops the node.
    """

    def __init__(self, namespace: str = DEFAULT_NAMESPACE, *, domain_id: int | None = None,
                 discovery: str = "localhost", depth: int = 100) -> None:
        if not namespace.startswith("/"):
            raise SessionError(f"ROS namespace must start with '/', got {namespace!r}")
        import_rclpy()
        from rclpy.qos import QoSProfile
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String, UInt8

        self.namespace = namespace.rstrip("/") or ""
        self._String, self._UInt8, self._Float64MultiArray = String, UInt8, Float64MultiArray
        self._Dimension = MultiArrayDimension
        self._lock = threading.Lock()
        self._ros = RosNodeThread("shadowpsr_study", domain_id=domain_id, discovery=discovery)
        qos = QoSProfile(depth=depth)
        types = {"gesture": String, "person_behaviour": String, "robot_behaviour": String, "action": UInt8,
                 "observation": UInt8, "prediction": Float64MultiArray, "step": String}
        self._publishers = {name: self._ros.node.create_publisher(types[name], self.topic(name), qos) for name in TOPICS}
        self.published_steps = 0

    def topic(self, name: str) -> str:
        """The full topic name of ``name`` (one of TOPICS)."""
        return f"{self.namespace}/{name}"

    def publish_gesture(self, label: str | None) -> None:
        """One frame's recognised gesture (None: no hand seen, published as "")."""
        if label is not None and label not in BEHAVIOURS:
            raise SessionError(f"gesture {label!r} is not one of {', '.join(BEHAVIOURS)} or None")
        with self._lock:
            self._publishers["gesture"].publish(self._String(data=label or ""))

    def publish_step(self, *, step: int, time_s: float, phase: str, person_behaviour: str, robot_behaviour: str,
                     action: int, observation: int, predicted_observation: Sequence[float],
                     origin: str = "", stage: str = "", exploration_probability: float = float("nan"),
                     test: str = "") -> None:
        """One step: Y_t, X_t, (A_t, O_t) and Pr(o | h, A_t); SessionError for values outside their range."""
        for label, value in (("person_behaviour", person_behaviour), ("robot_behaviour", robot_behaviour)):
            if value not in BEHAVIOURS:
                raise SessionError(f"{label} {value!r} is not one of {', '.join(BEHAVIOURS)}")
        for name, symbol in (("action", action), ("observation", observation)):
            if symbol not in (0, 1):
                raise SessionError(f"{name} must be 0 or 1, got {symbol!r}")
        prediction = [float(p) for p in predicted_observation]
        if not prediction or not all(math.isfinite(p) and -1e-9 <= p <= 1 + 1e-9 for p in prediction):
            raise SessionError(f"predicted_observation must be probabilities, got {prediction}")
        record = {
            "step": int(step), "time_s": float(time_s), "phase": str(phase),
            "person_behaviour": person_behaviour, "robot_behaviour": robot_behaviour,
            "action": int(action), "observation": int(observation), "predicted_observation": prediction,
            "origin": origin, "stage": stage, "test": test,
            "exploration_probability": None if math.isnan(exploration_probability) else float(exploration_probability),
        }
        array = self._Float64MultiArray(data=prediction)
        array.layout.dim = [self._Dimension(label="observation", size=len(prediction), stride=len(prediction))]
        with self._lock:
            self._publishers["person_behaviour"].publish(self._String(data=person_behaviour))
            self._publishers["robot_behaviour"].publish(self._String(data=robot_behaviour))
            self._publishers["action"].publish(self._UInt8(data=int(action)))
            self._publishers["observation"].publish(self._UInt8(data=int(observation)))
            self._publishers["prediction"].publish(array)
            self._publishers["step"].publish(self._String(data=json.dumps(record, sort_keys=True)))
            self.published_steps += 1

    def publish_record(self, record: StepRecord) -> None:
        """One step of the loop on the step topic."""
        self.publish_step(
            step=record.step, time_s=record.time_s, phase=record.phase, person_behaviour=record.person_behaviour,
            robot_behaviour=record.robot_behaviour, action=record.action, observation=record.observation,
            predicted_observation=record.predicted_observation, origin=record.origin, stage=record.stage,
            exploration_probability=record.exploration_probability, test=record.test,
        )

    def on_event(self, event: Event) -> None:
        """A subscriber of ``Session.events``: each frame's gesture and each step; the rest is ignored."""
        if isinstance(event, StepRecord):
            self.publish_record(event)
        elif isinstance(event, FrameRecord):
            perception = event.perception
            self.publish_gesture(perception.label if perception is not None else None)

    def close(self) -> None:
        self._ros.close()

    def __enter__(self) -> Ros2StudyPublisher:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
