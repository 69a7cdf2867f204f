"""Several people: association across views, tracking across frames, choosing one subject.

Conventions (shared by the modules of this package):

- Candidates: per view a NumPy array ``(P_v, K, 3)`` of 2D keypoints ``(x, y, confidence)`` in image pixels *with*
  lens distortion (as detectors and OpenPose write them); ``P_v`` may be 0. A missing keypoint has confidence 0
  (its coordinates may be NaN). ``K`` is any joint count (our 15 joints after ``adafuse.io.keypoints.map_to_joints``).
- Cameras: ``adafuse.geometry.camera.Cameras`` of shape ``(V,)`` for the full images.
- A person of one frame is a ``(V,)`` int array of candidate indices, ``-1`` where the person is not seen.
- 3D points are world metres; pixel distances are image pixels.

Modules: ``association`` (per frame, views -> people), ``tracking`` (frames -> stable IDs and segments),
``select`` (which person is *the* subject when one is asked for).
"""

from adafuse.people.association import Associator, Person, affinity_matrix, associate
from adafuse.people.select import SubjectChoice, select_subject
from adafuse.people.tracking import Tracks, root_positions, track

__all__ = ["Associator", "Person", "SubjectChoice", "Tracks", "affinity_matrix", "associate", "root_positions", "select_subject", "track"]
