"""Gesture perception (paper III-A): camera sources, the synthetic camera, calibration and classification.

Import from the submodules:
- ``perception.sources``: ``open_source(spec)``, ``VideoCaptureSource``, ``ImageFolderSource``;
  ``perception.frames``: ``FrameSource``, ``FramePacket``.
- ``perception.synthetic``: ``SyntheticCamera``; ``perception.person``: ``PersonAppearance``;
  ``perception.scene``: ``Nuisances``; ``perception.timeline``: ``Timeline``, ``Segment``.
- ``perception.calibration``: ``Calibration``, ``fit_calibration``;
  ``perception.pipeline``: ``GesturePipeline``, ``PerceptionResult``;
  ``perception.overlay``: ``draw_overlay``; ``perception.evaluation``: accuracy against ground truth;
  ``perception.roundtrip``: clips through a video file or JPEG and back (``video_round_trip``).
"""
