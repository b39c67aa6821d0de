"""The tracker's call pattern over a stream of images (the feature_tracker node's, socovs-track's
sequence and bag modes, the condition runs): a prior only when there is no track, and only while recent.

While the tracker has a track (the previous frame gave a pose from at least half of the dots, some
perhaps lost) it follows it, predicting the lost dots from that pose. Otherwise the dots are ordered
by the newest prior: the operator's hint (from `start`) or the last good pose (of a frame with every
dot measured, from when it was measured), each for `prior_timeout` seconds; after that, from scratch
(by size, when the dots' sizes tell them apart; identical dots then stay 'ambiguous' rather than
guessed).
"""
import math
from typing import Optional

import numpy as np

from socovs_ros.vision.tracker import DotTracker, TrackResult

PRIOR_KINDS = ('previous_frame', 'hint', 'previous', 'none')


class TrackingSession:
    """A DotTracker fed like the node feeds it. hint: T_camera_target at time `start` (s) or None."""

    def __init__(self, tracker: DotTracker, hint: Optional[np.ndarray] = None, start: float = 0.0):
        self.tracker = tracker
        self.prior = None if hint is None else (np.asarray(hint, dtype=float), start, 'hint')
        self.tracking = False

    def process(self, image: np.ndarray, encoding: str, now: float,
                prior_timeout: float = math.inf) -> tuple:
        """(TrackResult, what ordered the dots: one of PRIOR_KINDS) for the image taken at `now` (s)."""
        if self.tracker.has_track:
            prior, kind = None, 'previous_frame'
        elif self.prior is not None and now - self.prior[1] <= prior_timeout:
            prior, kind = self.prior[0], self.prior[2]
        else:
            self.prior, prior, kind = None, None, 'none'    # stale: detect from scratch from now on
        result: TrackResult = self.tracker.process(image, encoding, pose_hint=prior)
        self.tracking = result.status == 'ok' and result.pose is not None and not result.lost.any()
        if self.tracking:
            self.prior = (result.pose.T_camera_target, now, 'previous')
        return result, kind
