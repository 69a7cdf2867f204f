import numpy as np
import torch

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.infer import pose2sim_report as rep
from adafuse.io.export import write_trc

from infer_rig import make_cameras


def test_pose2sim_rule_drops_the_camera_that_disagrees():
    cams = make_cameras()
    rng = np.random.default_rng(0)
    X = torch.from_numpy(rng.uniform([-0.3, -0.3, 0.2], [0.3, 0.3, 1.6], (5, 15, 3)))
    uv = cams.project(X.unsqueeze(1).expand(-1, 4, -1, -1)).numpy()
    det = np.concatenate([uv, np.full(uv.shape[:-1] + (1,), 0.9)], -1)
    det[:, 2, 3, 0] += 120  # camera 3 is wrong about joint 3 in every frame
    P_all, U_all = rep.triangulate_direct(cams, det)
    P, U = rep.triangulate_direct(cams, det, rule_px=15.0)
    assert U_all[:, 2, 3].all() and not U[:, 2, 3].any()
    assert U[:, :, [0, 1, 2, 4]].all()
    assert np.abs(P - X.numpy()).max() < 1e-6
    assert np.abs(P_all[:, 3] - X.numpy()[:, 3]).max() > 0.005
    det[:, 1:, 5, 2] = 0.1  # below the likelihood threshold in 3 cameras: one camera left, so missing
    P, _ = rep.triangulate_direct(cams, det, rule_px=15.0)
    assert np.isnan(P[:, 5]).all() and np.isfinite(P[:, 4]).all()


def test_reference_axes_and_joints(tmp_path):
    names = ["RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "Neck", "Head", "RShoulder", "RElbow", "RWrist",
             "LShoulder", "LElbow", "LWrist"]
    X = np.random.default_rng(1).uniform(-1, 1, (3, len(names), 3))  # Z-up world
    write_trc(tmp_path / "p.trc", X, names, 60.0, up="y")  # written the way Pose2Sim writes (Y-up)
    ref = rep.load_reference(tmp_path / "p.trc")
    J = {n: i for i, n in enumerate(OCCLUSION_PERSON)}
    np.testing.assert_allclose(ref[:, J["rknee"]], X[:, names.index("RKnee")])
    np.testing.assert_allclose(ref[:, J["root"]], 0.5 * (X[:, 0] + X[:, 3]))
    assert np.isnan(ref[:, J["belly"]]).all()
    d = rep.compare(ref + np.array([0.003, 0, 0]), ref)
    assert abs(d["all"]["median_mm"] - 3.0) < 1e-6 and d["per_joint"]["root"]["median_mm"] is not None
