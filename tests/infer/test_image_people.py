"""Several people in image mode: detector boxes per person -> the backbone per box -> association and tracking as
in keypoints mode -> one reconstruction per person (stand-in detector and backbone; the real ones need fetched
model files)."""

import numpy as np
import torch

from adafuse.config.infer import InferConfig
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.infer import pipeline
from adafuse.io.keypoints import mapping_matrix
from adafuse.models.base import Backbone, HeatmapOutput
from adafuse.models.detector import Detections
from adafuse.models.keypoints import box_affine, keypoints_to_heatmaps

from infer_rig import BODY_25B_REST, make_cameras, write_frame_images, write_pose2sim_toml

T = 6


def two_people():
    """(T, 2, 15, 3) world joints: one person walking, one standing 1.2 m away."""
    t = np.arange(T)
    walk = BODY_25B_REST[None] + np.stack([0.05 * t - 0.6, 0 * t, 0 * t], -1)[:, None]
    still = np.repeat(BODY_25B_REST[None] + np.array([0.7, 0.6, 0.0]), T, 0)
    return np.stack([np.einsum("jk,tkc->tjc", mapping_matrix("BODY_25B"), w) for w in (walk, still)], 1)


class Detector:
    """Both people's boxes, in an order that changes with the frame (the tracker must not rely on it)."""

    def __init__(self, uv):
        self.uv = uv  # (T, V, 2, 15, 2)

    def detect_image(self, image):
        t, v = int(image[0, 0, 2]), int(image[0, 0, 1])
        order = [0, 1] if (t + v) % 2 else [1, 0]
        p = self.uv[t, v, order].numpy()
        boxes = np.concatenate([p.min(1) - 40, p.max(1) + 40], -1)
        return Detections(boxes, np.zeros((2, 4, 2)), np.array([0.9, 0.9]))


class PersonBackbone(Backbone):
    """Renders, in each box, the 2D joints of the person whose projection it holds."""

    joint_names = OCCLUSION_PERSON

    def __init__(self, uv):
        self.uv = uv

    def predict(self, images, boxes):
        t, v = int(images[0, 0, 0, 0, 2]), int(images[0, 0, 0, 0, 1])
        P = boxes.shape[1]
        centre = (boxes[0, :, :2] + boxes[0, :, 2:]) / 2  # (P, 2)
        people = self.uv[t, v].float()  # (2, 15, 2)
        who = (people.mean(1)[None] - centre[:, None]).norm(dim=-1).argmin(1)  # (P,)
        pts = people[who].unsqueeze(0)  # (1, P, 15, 2)
        A = box_affine(boxes.double(), (64, 64), 1.25)
        hm = keypoints_to_heatmaps(pts.double(), torch.full((1, P, 15), 0.9, dtype=torch.float64), A, (64, 64), 2.0)
        return HeatmapOutput(hm.float(), A.float())


def test_image_mode_reconstructs_each_person_from_its_own_boxes(tmp_path, monkeypatch):
    cams = make_cameras()
    world = two_people()
    uv = cams.project(torch.from_numpy(world).unsqueeze(1).expand(T, 4, 2, 15, 3).reshape(T, 4, 30, 3))
    uv = uv.reshape(T, 4, 2, 15, 2)
    write_frame_images(tmp_path / "images", cams, T)
    calib = write_pose2sim_toml(tmp_path / "calib.toml", cams)
    monkeypatch.setattr(pipeline, "_load_detector", lambda *a, **k: Detector(uv))
    monkeypatch.setattr(pipeline, "_load_backbone", lambda *a, **k: PersonBackbone(uv))
    res = pipeline.run_inference(
        pipeline.InferenceInputs(calib, tmp_path / "out", images=tmp_path / "images"),
        InferConfig(method="scorefuse", fps=25.0, overlays=0, plot=False, joints="occlusion_person",
                    people=dataclasses_replace_people("2")), progress=False, log=lambda m: None)
    people = [res, *res.people[1:]] if res.people else [res]
    assert len(people) == 2
    # each reconstruction is one of the two people, all frames, within 1 cm; together they are both
    matched = set()
    for r in people:
        err = [np.nanmedian(np.linalg.norm(r.joints - world[:, k], axis=-1)) for k in range(2)]
        k = int(np.argmin(err))
        assert err[k] < 0.01 and r.valid.all()
        matched.add(k)
    assert matched == {0, 1}
    assert (tmp_path / "out").is_dir() and len(list((tmp_path / "out").glob("*.trc"))) == 2


def dataclasses_replace_people(count):
    import dataclasses

    return dataclasses.replace(InferConfig().people, count=count)
