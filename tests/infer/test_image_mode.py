"""Video / image mode with a stand-in backbone and detector (the real ones need fetched model files)."""

import cv2
import numpy as np
import pytest
import torch


from adafuse.config.infer import InferConfig  # noqa: E402
from adafuse.data.joints import OCCLUSION_PERSON  # noqa: E402
from adafuse.infer import pipeline, sources  # noqa: E402
from adafuse.models.detector import Detections  # noqa: E402
from adafuse.io.keypoints import mapping_matrix  # noqa: E402
from adafuse.models.keypoints import box_affine, keypoints_to_heatmaps  # noqa: E402
from adafuse.models.base import Backbone, HeatmapOutput  # noqa: E402

from infer_rig import BODY_25B_REST, make_cameras, write_frame_images, write_pose2sim_toml  # noqa: E402

T = 5


def scene():
    cams = make_cameras()
    t = np.arange(T)
    world = BODY_25B_REST[None] + np.stack([0.15 * np.sin(t / 2), 0.03 * t, 0 * t], -1)[:, None]
    joints = np.einsum("jk,tkc->tjc", mapping_matrix("BODY_25B"), world)  # (T, 15, 3)
    uv = cams.project(torch.from_numpy(joints).unsqueeze(1).expand(T, 4, 15, 3))  # (T, V, 15, 2)
    return cams, joints, uv


class FakeDetector:
    def __init__(self, uv):
        self.uv, self.calls = uv, 0

    def detect_image(self, image):
        self.calls += 1
        t, v = int(image[0, 0, 2]), int(image[0, 0, 1])  # read back as RGB
        p = self.uv[t, v].numpy()
        box = np.concatenate([p.min(0) - 40, p.max(0) + 40])
        kps = np.stack([p[0], p[0], p[8], p[8]])
        return Detections(box[None], kps[None], np.array([0.9]))


class FakeBackbone(Backbone):
    """Renders the true 2D joints as heatmaps in the crop of the box it is given."""

    joint_names = OCCLUSION_PERSON

    def __init__(self, uv):
        self.uv, self.boxes = uv, []

    def predict(self, images, boxes):
        t = int(images[0, 0, 0, 0, 2])  # RGB: the frame is in blue
        self.boxes.append(boxes.clone())
        A = box_affine(boxes.double(), (64, 64), 1.25)
        pts = self.uv[t].unsqueeze(0)
        inside = ((pts - boxes[..., None, :2]) >= -100).all(-1) & ((boxes[..., None, 2:] - pts) >= -100).all(-1)
        conf = 0.9 * inside.double()
        hm = keypoints_to_heatmaps(pts, conf, A, (64, 64), 2.0)
        return HeatmapOutput(hm.float(), A.float())


def test_image_mode_tracks_the_person_from_the_previous_pose(tmp_path, monkeypatch):
    cams, joints, uv = scene()
    write_frame_images(tmp_path / "images", cams, T)
    calib = write_pose2sim_toml(tmp_path / "calib.toml", cams)
    det, bb = FakeDetector(uv), FakeBackbone(uv)
    monkeypatch.setattr(pipeline, "_load_detector", lambda cfg: det)
    monkeypatch.setattr(pipeline, "_load_backbone", lambda cfg: bb)
    res = pipeline.run_inference(
        pipeline.InferenceInputs(calib, tmp_path / "out", images=tmp_path / "images"),
        InferConfig(method="scorefuse", fps=25.0, overlays=1, joints="occlusion_person"), progress=False, log=lambda m: None)
    assert det.calls == 4  # the detector ran once per camera on the first frame only
    assert len(bb.boxes) == T
    err = np.linalg.norm(res.joints - joints, axis=-1)
    assert res.valid.all() and np.median(err) < 0.01 and err.max() < 0.03
    # later boxes come from the previous 3D pose projected: they contain this frame's joints
    for t in range(1, T):
        b = bb.boxes[t][0]
        p = uv[t]
        assert bool(((p >= b[:, None, :2] - 30) & (p <= b[:, None, 2:] + 30)).all())
    assert len(list((tmp_path / "out" / "overlays").glob("*.jpg"))) == 4


def test_frame_reader_video(tmp_path):
    path = tmp_path / "cam01.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    if not w.isOpened():
        pytest.skip("no video writer in this OpenCV build")
    for t in range(6):
        w.write(np.full((48, 64, 3), 40 * t, np.uint8))
    w.release()
    r = sources.FrameReader(videos=[path, path])
    assert r.length == 6 and r.fps == pytest.approx(30.0) and r.names == ["cam01", "cam01"]
    a = r.read(3)
    assert a[0].shape == (48, 64, 3) and abs(int(a[0].mean()) - 120) < 10
    assert abs(int(r.read(1)[1].mean()) - 40) < 10  # seeking back works
    r.close()


def test_detector_anchors():
    from adafuse.models.detector import anchors

    a = anchors()
    assert a.shape == (2254, 2)
    np.testing.assert_allclose(a[0], [0.5 / 28, 0.5 / 28])
    np.testing.assert_allclose(a[1], a[0])  # two anchors per location at stride 8
    np.testing.assert_allclose(a[2], [1.5 / 28, 0.5 / 28])
    np.testing.assert_allclose(a[28 * 28 * 2], [0.5 / 14, 0.5 / 14])
    tail = a[28 * 28 * 2 + 14 * 14 * 2 :]
    assert tail.shape == (7 * 7 * 6, 2) and (tail[:6] == tail[0]).all()  # 3 layers of stride 32 share locations


def test_real_detector_if_fetched():
    from adafuse.models.store import cache_dir

    model = cache_dir() / "blazepose-full" / "pose_detection.tflite"
    # The README's test command fetches the models first; a missing model is a failure, not a skip.
    assert model.is_file(), "blazepose-full not fetched: run `adafuse models fetch`"
    from adafuse.models.detector import PersonDetector

    empty = PersonDetector(model).detect_image(np.full((480, 640, 3), 128, np.uint8))
    assert empty.boxes.shape[1:] == (4,) and empty.keypoints.shape[1:] == (4, 2)
