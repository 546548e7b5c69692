"""Entity paths of a session's Rerun recording, in one place for the writer, readers and tests.

Rows per entity (what `shadowpsr replay --check` and the tests expect):
per recorded video frame (full-video consent, at most ``video_fps``): CAMERA_IMAGE;
per camera frame: FRAME_ENTITIES (GESTURE_PROBABILITIES and GESTURE_LABEL only where the loop
sees pixels; ROBOT_Q_* and every ``ARM/<link>`` pose only with an arm), and OVERLAY_POINTS
where consent allows landmarks and the hand was found;
per step: every path in STEP_ENTITIES (CORE_TESTS holds Pr(q | h) of every core test as one
vector, NaN for a test no longer in the core set after discovery);
per survey: SURVEY and SURVEY_RATINGS; per protocol transition: PROTOCOL and PROTOCOL_STATE;
per alert: ALERTS; per note: NOTES; at most ``shadow_hz`` per second of running phase: SHADOW_IMAGE;
once (static): ROBOT_MODEL, the arm's geometry under ARM, the wall camera WALL_CAMERA.
"""

from __future__ import annotations

CAMERA = "camera"
CAMERA_IMAGE = "camera/image"  # rr.EncodedImage, JPEG
OVERLAY_POINTS = "camera/overlay"  # rr.Points2D: wrist, hand centre, fingertip 1, fingertip 2 [px]

PERCEPTION = "perception"
GESTURE_PROBABILITIES = "perception/probabilities"  # rr.Scalars (3,): p(Nod), p(Talk), p(None)
GESTURE_LABEL = "perception/label"  # rr.TextLog: the frame's label, "no hand" when none was found

LOOP = "loop"
LOOP_ACTION = "loop/action"  # rr.Scalars: A_t (III-B)
LOOP_OBSERVATION = "loop/observation"  # rr.Scalars: O_t
LOOP_BEHAVIOURS = "loop/behaviours"  # rr.Scalars (2,): index of X_t, index of Y_t in BEHAVIOURS
LOOP_STEP_LOG = "loop/steps"  # rr.TextLog: "X=Nod Y=Talk A=1 O=1 exploration"

STRIP = "strip"  # the behaviour strip as lanes over time (rr.StateChange, one row per step)
STRIP_PERSON = "strip/person"  # Y_t
STRIP_ROBOT = "strip/robot"  # X_t
STRIP_PAIR = "strip/pair"  # "A_t O_t", e.g. "0 0"

CONTROLLER = "controller"
CONTROLLER_STAGE = "controller/stage"  # rr.TextLog: exploration / discovery / exploitation
CONTROLLER_EXPLORATION = "controller/exploration_probability"  # rr.Scalars: alpha of Algorithm 1

PSR = "psr"
PREDICTED_OBSERVATION = "psr/predicted_observation"  # rr.Scalars (2,): Pr(o | h, A_t)
PREDICTION_ERROR = "psr/prediction_error"  # rr.Scalars: 1 if Pr(O_t) <= 0.5 (III-C)
CORE_TESTS = "psr/core_tests"  # rr.Scalars (n_tests,): Pr(q | h) per core test, series named "[0 0][1 0]"

ROBOT = "robot"
ROBOT_MODEL = "robot/model"  # rr.TextDocument, static: joint names and the URDF
ROBOT_Q_COMMANDED = "robot/q_commanded"  # rr.Scalars (n_joints,) [rad]
ROBOT_Q_MEASURED = "robot/q_measured"  # rr.Scalars (n_joints,) [rad]

WORLD = "world"  # the 3D scene: the arm and its shadow wall, z up [m]
ARM = "world/arm"  # ARM/<link>: rr.Transform3D per frame (the link's pose from the measured joints);
#                    ARM/<link>/<geometry>: the link's visual geometry, static
WALL = "world/wall"
WALL_CAMERA = "world/wall/camera"  # rr.Pinhole + rr.Transform3D, static: puts the shadow image on the wall
SHADOW_IMAGE = "world/wall/camera/shadow"  # rr.EncodedImage: the arm's shadow as the person saw it

SURVEY = "survey/answers"  # rr.TextLog, one per survey
SURVEY_RATINGS = "survey/ratings"  # rr.Scalars (2,): q1, q2
PROTOCOL = "protocol/transitions"  # rr.TextLog, one per transition
PROTOCOL_STATE = "protocol/state"  # rr.StateChange, one per transition: the state entered
ALERTS = "alerts"  # rr.TextLog, one per alert (camera lost / back, loop error)
NOTES = "notes"  # rr.TextLog, one per note (the experimenter's, and role changes)

FRAME_ENTITIES: tuple[str, ...] = (GESTURE_PROBABILITIES, GESTURE_LABEL, ROBOT_Q_COMMANDED, ROBOT_Q_MEASURED)
STEP_ENTITIES: tuple[str, ...] = (
    LOOP_ACTION, LOOP_OBSERVATION, LOOP_BEHAVIOURS, LOOP_STEP_LOG, STRIP_PERSON, STRIP_ROBOT, STRIP_PAIR,
    CONTROLLER_STAGE, CONTROLLER_EXPLORATION, PREDICTED_OBSERVATION, PREDICTION_ERROR, CORE_TESTS,
)

TIMELINE_STEP = "step"  # sequence: session-wide step counter (0, 1, ... over all phases)
TIMELINE_TIME = "time"  # duration: the session clock [s]
TIMELINE_FRAME = "frame"  # sequence: camera frame index


def arm_link(link: str) -> str:
    """The entity of one link of the arm (its pose per frame; its geometry below it)."""
    return f"{ARM}/{link}"
