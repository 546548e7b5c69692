"""Finding the hand in two colour views of each frame: the camera's own colours first.

A participant's skin keeps its camera colour from room to room under the same light, whatever
the walls: that is the view (perception.masks.COLOUR_VIEWS "camera") read first, unless the
person's calibration found it clearly worse on their own clip. Grey-world normalisation
("normalised") maps a coloured light to the same colours, so it finds a hand the camera's
colours lose under a light unlike the calibration's, but a coloured wall tints its estimate
and can move the skin out of the table learned for it. So the second view is only asked when
the first loses the hand in a frame (no marker, no hand, or a hand whose size is unlike the
calibration's, whose side of the band is unclear or that runs on to the frame edge: the table
cut it up or joined a sleeve or the background to it), and its answer is taken only when it is better. Both views' gains are
updated every frame, so each keeps its running estimate of the clip's colours. Where the
primary has lost this person's hand for LEAD_AFTER frames in a row and the alternative read
them, the alternative is asked first (one reading a frame, not two), and the primary first
again every RECHECK_EVERY frames: when it reads the hand then, it leads again.

Where both views lose the hand in a frame that shows the calibration's room (perception.room),
the camera view reads it once more in the calibration clip's colours: the camera's exposure
and white balance may have drifted since the calibration, which the session's own running
estimate cannot see. It is the last reading, not the first, because a room whose walls differ
from the calibration's only in colour passes for a drift, and a reading the normalised view
would make well is better than one the camera view makes in such colours.

``ColourViews().locate(image, primary, alternative)`` is what the pipeline and calibration's own
pass over its clip call; with no alternative it is ``locate_hand`` in the primary's colours.
"""

from __future__ import annotations

import numpy as np

from perception.anchor import SkinAnchor
from perception.hand import STATE_NO_HAND, STATE_NO_MARKER, STATE_OK, STATE_UNSURE, HandObservation, SegmentationParams, locate_hand
from perception.masks import WhiteBalance
from perception.room import RoomReference

RANK = {STATE_NO_MARKER: 0, STATE_NO_HAND: 1, STATE_UNSURE: 2, STATE_OK: 3}  # better readings rank higher
# unsure for what may be a colour reason (the table cut the hand up, or joined a sleeve or the background
# to it, which then runs on to the frame edge): the other view may read it
ASK_OTHER_UNSURE = ("hand size unlike the calibration", "hand side unclear", "hand at the frame edge")
LEAD_AFTER = 10  # frames in a row read in the alternative's colours, after which it is asked first (saves a reading)
RECHECK_EVERY = 15  # while the alternative leads, the primary is asked first again every this many frames
ROOM_APART = 0.05  # [log gain] the calibration room's colours are read only when some channel's gain is this far from the view's own


class ColourViews:
    """The hand in the primary view's colours, or in the alternative's where the primary loses it (module docstring).

    ``anchored``: the normalised view keeps its colours on the person's palm (perception.anchor);
    off for calibration's own pass over the clip its palm reference comes from. The running
    gains (and the anchor) are kept per colour view, so the views may be swapped between frames.
    ``room``: the calibration clip's (perception.room): where both views lose the hand in a frame of
    that room, the camera view reads it once more in the calibration clip's colours.
    """

    def __init__(self, anchored: bool = True, room: RoomReference | None = None) -> None:
        self.anchored = anchored
        self.room = room  # the calibration clip's room: the camera view's colours are brought back to it (perception.room)
        self._balances: dict[str, WhiteBalance] = {}
        self._anchors: dict[str, SkinAnchor] = {}
        self.used: SegmentationParams | None = None  # the view whose reading the last ``locate`` returned
        self._alternative_run = 0  # frames in a row whose reading was the alternative's
        self._since_check = 0  # frames since the primary was last asked first

    def reset(self) -> None:
        self._alternative_run = self._since_check = 0
        for balance in self._balances.values():
            balance.reset()
        for anchor in self._anchors.values():
            anchor.reset()

    def locate(self, image: np.ndarray, primary: SegmentationParams,
               alternative: SegmentationParams | None = None) -> HandObservation:
        """The hand in this BGR frame; call once per frame, in order."""
        views = [primary] if alternative is None else [primary, alternative]
        gains = {view.colours: self._balance(view.colours).update(image) if view.white_balance else None for view in views}
        first, second = primary, alternative
        if alternative is not None and self._alternative_run >= LEAD_AFTER:  # the primary has lost this person here
            self._since_check += 1
            if self._since_check < RECHECK_EVERY:
                first, second = alternative, primary
            else:
                self._since_check = 0
        observation, self.used = self._locate(first, image, gains[first.colours]), first
        if second is not None and _ask_other(observation):
            other = self._locate(second, image, gains[second.colours])
            if RANK[other.state] > RANK[observation.state]:
                observation, self.used = other, second
        if self.room is not None and _ask_other(observation):  # both views lost it: the calibration room's colours
            camera = next((view for view in views if view.colours == "camera" and view.white_balance), None)
            if camera is not None:
                again = self._in_room(camera, image, gains[camera.colours])
                if again is not None and RANK[again.state] > RANK[observation.state]:
                    observation, self.used = again, camera
        if alternative is not None and self.used is alternative:
            self._alternative_run += 1
        elif observation.state == STATE_OK:
            self._alternative_run = 0  # the primary reads the hand again: it leads
        return observation

    def _in_room(self, view: SegmentationParams, image: np.ndarray, running: np.ndarray | None) -> HandObservation | None:
        """The camera view's reading with the frame's colours brought back to the calibration clip's
        (perception.room), or None when the frame does not show the calibration's room or those
        colours are all but the view's own (``running`` gains): the same reading again, give or take noise."""
        gains = self.room.gains(image) if self.room is not None else None
        if gains is None or (running is not None and float(np.abs(np.log(gains / running)).max()) < ROOM_APART):
            return None
        return locate_hand(image, view, gains)

    def _balance(self, colours: str) -> WhiteBalance:
        if colours not in self._balances:
            self._balances[colours] = WhiteBalance(colours)
        return self._balances[colours]

    def _locate(self, view: SegmentationParams, image: np.ndarray, gains: np.ndarray | None) -> HandObservation:
        if not (self.anchored and view.colours == "normalised"):
            return locate_hand(image, view, gains)
        if view.colours not in self._anchors:
            self._anchors[view.colours] = SkinAnchor()
        return self._anchors[view.colours].locate(image, view, gains)


def _ask_other(observation: HandObservation) -> bool:
    if observation.state in (STATE_NO_MARKER, STATE_NO_HAND):
        return True
    return observation.state == STATE_UNSURE and observation.reason in ASK_OTHER_UNSURE
