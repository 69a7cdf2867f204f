import pytest
import torch

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import MissingDependencyError, ShapeError
from adafuse.models import store
from adafuse.models.codec import decode, encode
from adafuse.geometry.conversions import apply_affine
from adafuse.models.pretrained import DERIVED, EXACT, NUM_LANDMARKS, blazepose_to_joints, input_to_blazepose_heatmap


def _landmark_heatmaps(seed=0):
    g = torch.Generator().manual_seed(seed)
    pos = 10 + 44 * torch.rand(2, NUM_LANDMARKS, 2, generator=g, dtype=torch.float64)
    hm, _ = encode(pos, (64, 64), 1.5)
    return hm * 0.9, pos


def test_exact_channels_are_copied_and_derived_are_midpoints():
    hm, pos = _landmark_heatmaps()
    out = blazepose_to_joints(hm, OCCLUSION_PERSON, derived_sigma=1.5)
    assert out.shape == (2, 15, 64, 64)
    for name, i in EXACT.items():
        assert torch.equal(out[:, OCCLUSION_PERSON.index(name)], hm[:, i])
    coords, peaks = decode(out, "taylor")
    root = (pos[:, 23] + pos[:, 24]) / 2
    neck = (pos[:, 11] + pos[:, 12]) / 2
    for name, want in (("root", root), ("neck", neck), ("belly", (root + neck) / 2)):
        j = OCCLUSION_PERSON.index(name)
        assert torch.allclose(coords[:, j], want, atol=1e-4), name
        # amplitude = the weaker parent's maximum (each at most 0.9, sampled off-centre)
        assert (peaks[:, j] <= 0.9 + 1e-9).all() and (peaks[:, j] > 0.6).all()
    assert set(EXACT) | set(DERIVED) == set(OCCLUSION_PERSON)


def test_all_33_landmarks_under_pose2sim_names():
    from adafuse.io.keypoints import SKELETONS

    raw = torch.rand(2, NUM_LANDMARKS, 64, 64)
    out = blazepose_to_joints(raw, SKELETONS["BLAZEPOSE"])
    assert out.shape == (2, 33, 64, 64) and torch.equal(out, raw[:, :33])


def test_derived_peak_is_the_weaker_parent():
    hm, _ = _landmark_heatmaps()
    hm[:, 23] *= 0.2  # left hip barely seen
    out = blazepose_to_joints(hm)
    _, peaks = decode(out, "taylor")
    assert peaks[:, OCCLUSION_PERSON.index("root")].max() < 0.2
    assert peaks[:, OCCLUSION_PERSON.index("neck")].min() > 0.6


def test_heatmap_affine_puts_cell_i_at_continuous_4i():
    # MediaPipe's continuous coordinate 4i is pixel-centre coordinate 4i - 0.5
    pts = torch.tensor([[-0.5, -0.5], [4 * 10 - 0.5, 4 * 63 - 0.5], [255.5, 255.5]])
    assert torch.allclose(apply_affine(input_to_blazepose_heatmap(), pts), torch.tensor([[0.0, 0.0], [10.0, 63.0], [64.0, 64.0]]))


def test_bad_inputs():
    with pytest.raises(ShapeError, match="39"):
        blazepose_to_joints(torch.zeros(1, 33, 64, 64))
    with pytest.raises(ShapeError, match="chin"):
        blazepose_to_joints(torch.zeros(1, 39, 8, 8), ("root", "chin"))


def test_missing_model_names_the_fetch_command(tmp_path, monkeypatch):
    monkeypatch.setenv("ADAFUSE_CACHE", str(tmp_path))
    from adafuse.models.pretrained import BlazePose

    with pytest.raises(MissingDependencyError, match="adafuse models fetch blazepose-heavy") as exc:
        BlazePose("heavy")
    assert "\n" not in str(exc.value)


def _cached_full():
    # The README's test command fetches the models first; a missing model is a failure, not a skip.
    assert store.status("blazepose-full") == "ok", "blazepose-full not in the cache: run `adafuse models fetch`"


def test_blazepose_runs_and_follows_the_contract():
    _cached_full()
    from adafuse.models.pretrained import BlazePose

    bb = BlazePose("full", num_threads=1)
    images = torch.randint(0, 255, (1, 2, 120, 160, 3), dtype=torch.uint8)
    boxes = torch.tensor([[40.0, 10.0, 100.0, 110.0], [0.0, 0.0, 160.0, 120.0]]).expand(1, 2, 4)
    out = bb(images, boxes)
    assert out.heatmaps.shape == (1, 2, 15, 64, 64)
    assert out.heatmaps.min() >= 0 and out.heatmaps.max() <= 1
    from adafuse.models.crops import crop_boxes

    _, A = crop_boxes(images, boxes, (256, 256))
    assert torch.allclose(out.affine, input_to_blazepose_heatmap() @ A)
    raw = bb.raw_heatmaps(torch.rand(1, 3, 256, 256))
    assert raw.shape == (1, 39, 64, 64)
