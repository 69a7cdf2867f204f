"""Read and write camera calibration files as ``Cameras`` of shape (V,).

Formats (``load_calibration`` picks by name and content; ``save_calibration`` by name):

- ``*.toml``: Pose2Sim / anipose ``[cam_N]`` tables with ``name``, ``size`` [w, h], ``matrix`` 3x3, ``distortions``
  (k1, k2, p1, p2[, k3]), ``rotation`` (Rodrigues, world to camera), ``translation`` (world to camera, metres),
  ``fisheye``. Cameras are ordered by section key in natural order (``cam_10`` after ``cam_2``), not as strings.
- EasyMocap OpenCV FileStorage: a folder holding ``intri.yml`` and ``extri.yml`` (or the path of either): ``names``,
  ``K_<name>``, ``dist_<name>``, optional ``H_<name>``/``W_<name>``; ``R_<name>`` (Rodrigues) or ``Rot_<name>``,
  ``T_<name>``.
- ``*.qca.txt``: Qualisys export, converted exactly as Pose2Sim does (focal length, principal point and distortion
  divided by 64, minus the video field of view's offset; 4 distortion coefficients, radialDistortion3 ignored;
  rotation transposed, millimetres to metres, camera centre to world-to-camera, then turned by pi about the camera
  x axis; video cameras only, in natural order of their serial).
- ``*.json``: official AdaFuse / Human3.6M camera dicts ``{name: {R, T, fx, fy, cx, cy, k, p}}`` (or a list of such
  dicts with ``name``), ``x_cam = R (X - T)``, T the camera centre in millimetres.

Every malformed input raises ``CalibrationError`` naming the file, the table/key (or line) and what was expected.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from adafuse.errors import CalibrationError
from adafuse.geometry.camera import Cameras
from adafuse.geometry.conversions import (
    cameras_from_h36m,
    extrinsics_to_h36m,
    matrix_to_rodrigues,
    rodrigues_to_matrix,
)

__all__ = ["load_calibration", "save_calibration", "detect_format", "describe", "natural_key", "check_cameras",
           "FORMATS"]

FORMATS = ("toml", "easymocap", "qualisys", "official")


def natural_key(s: str) -> list:
    """Sort key that orders embedded numbers numerically (``cam_2`` < ``cam_10``)."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]


# ---- small validated accessors ---------------------------------------------------------------------------------------
def _has_bool(value: Any) -> bool:
    if isinstance(value, (list, tuple)):
        return any(_has_bool(v) for v in value)
    return isinstance(value, (bool, np.bool_))


def _num_array(value: Any, shape: tuple[int, ...], where: str, what: str) -> np.ndarray:
    if _has_bool(value):  # [1280, true] would become [1280, 1] without a word
        raise CalibrationError(f"{where}: expected {what} (numbers), got {str(value)[:80]}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: expected {what}, got {str(value)[:80]}") from None
    if arr.dtype.kind not in "iuf":  # a string "1000" or a bool is not a number (numpy would convert them)
        raise CalibrationError(f"{where}: expected {what} (numbers), got {str(value)[:80]}")
    arr = arr.astype(np.float64)
    if arr.shape != shape:
        raise CalibrationError(f"{where}: expected {what} (shape {shape}), got shape {arr.shape}: {value!r}")
    if not np.isfinite(arr).all():
        raise CalibrationError(f"{where}: expected finite numbers, got {value!r}")
    return arr


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise CalibrationError(f"{path}: not a text file (expected {what})") from None
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read ({exc.strerror})") from None


def _number(value: Any, where: str) -> float:
    """A finite float from a JSON/YAML number; a string, bool or list is an error naming ``where``."""
    if isinstance(value, (list, tuple)) and len(value) == 1:  # official files write [[fx]] sometimes
        return _number(value[0], where)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise CalibrationError(f"{where}: expected a number, got {value!r}")
    return float(value)


# centres closer than this are one place: two cameras there see no parallax and triangulate nothing
MIN_BASELINE_M = 1e-3


def check_cameras(cams: Cameras, where: str | Path) -> Cameras:
    """Sanity rules every loaded calibration obeys, else ``CalibrationError`` naming ``where`` and the camera.

    Finite values, K invertible and R a rotation (``Cameras.validate``), focal lengths > 0, image width and
    height > 0, unique camera names, and camera centres at least ``MIN_BASELINE_M`` (1 mm) apart.

    Args:
        cams: ``Cameras`` of shape (V,).
        where: the file, for the message.
    """
    names = _cam_names(cams)
    for i, name in enumerate(names):  # before validate(): "focal length 0" says more than "K is singular"
        fx, fy = float(cams.K[i, 0, 0]), float(cams.K[i, 1, 1])
        if not (fx > 0 and fy > 0):
            raise CalibrationError(f"{where}: camera {name!r}: focal length ({fx:g}, {fy:g}) px must be > 0")
        w, h = (float(v) for v in cams.size[i])
        if not (w > 0 and h > 0):
            raise CalibrationError(f"{where}: camera {name!r}: image size {w:g}x{h:g} must be > 0")
    try:
        cams.validate()
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {exc}") from None
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise CalibrationError(f"{where}: camera name {twice[0]!r} is used by several cameras; names must be unique")
    C = cams.centers().double()
    d = (C[:, None] - C[None]).norm(dim=-1) + torch.eye(len(C), dtype=C.dtype) * 1e9
    if len(C) > 1 and float(d.min()) < MIN_BASELINE_M:
        i, j = divmod(int(d.argmin()), len(C))
        raise CalibrationError(f"{where}: cameras {names[i]!r} and {names[j]!r} are at one place (centres "
                               f"{float(d[i, j]) * 1000:.3g} mm apart); each camera needs its own position")
    return cams


def _build(path: Path, names, K, R, t, dist, size) -> Cameras:
    if not names:
        raise CalibrationError(f"{path}: no cameras found")
    cams = Cameras.create(
        torch.tensor(np.stack(K)),
        torch.tensor(np.stack(R)),
        torch.tensor(np.stack(t)),
        torch.tensor(np.stack(dist)),
        torch.tensor(np.stack(size)),
        names,
        validate=False,
    )
    return check_cameras(cams, path)


def _write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix or ".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _cam_names(cams: Cameras) -> list[str]:
    V = cams.shape[0]
    return list(cams.names) if len(cams.names) == V else [f"cam_{i + 1:02d}" for i in range(V)]


def _check_cams(cams: Cameras) -> Cameras:
    if not isinstance(cams, Cameras) or len(cams.shape) != 1:
        shape = tuple(cams.shape) if isinstance(cams, Cameras) else type(cams).__name__
        raise CalibrationError(f"cams must be Cameras of shape (V,), got {shape}")
    return cams.to(dtype=torch.float64)


# ---- Pose2Sim / anipose TOML ---------------------------------------------------------------------------------------
def read_toml(path: Path) -> Cameras:
    try:
        data = tomllib.loads(_read_text(path, "a Pose2Sim/anipose TOML calibration"))
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{path}: not valid TOML: {exc}") from None
    keys = sorted((k for k, v in data.items() if isinstance(v, dict) and k != "metadata"), key=natural_key)
    if not keys:
        raise CalibrationError(
            f"{path}: expected [cam_N] tables with name, size, matrix, distortions, rotation, translation"
        )
    names, Ks, Rs, ts, ds, ss = [], [], [], [], [], []
    for key in keys:
        tab = data[key]
        for req in ("matrix", "distortions", "rotation", "translation"):
            if req not in tab:
                raise CalibrationError(
                    f"{path}: [{key}] has no key {req!r} (expected name, size, matrix, distortions, rotation, translation)"
                )
        if tab.get("fisheye", False):
            raise CalibrationError(
                f"{path}: [{key}].fisheye = true: the fisheye model is not supported (expected fisheye = false)"
            )
        K = _num_array(tab["matrix"], (3, 3), f"{path}: [{key}].matrix", "a 3x3 matrix of numbers")
        d = np.asarray(tab["distortions"], dtype=object)
        if d.ndim != 1 or len(d) not in (4, 5):
            raise CalibrationError(
                f"{path}: [{key}].distortions: expected 4 or 5 numbers (k1, k2, p1, p2[, k3]), got {tab['distortions']!r}"
            )
        d = _num_array(tab["distortions"], (len(d),), f"{path}: [{key}].distortions", "numbers")
        d = np.concatenate([d, np.zeros(5 - len(d))])
        rvec = _num_array(tab["rotation"], (3,), f"{path}: [{key}].rotation", "a Rodrigues vector of 3 numbers")
        t = _num_array(tab["translation"], (3,), f"{path}: [{key}].translation", "3 numbers")
        if "size" in tab:
            size = _num_array(tab["size"], (2,), f"{path}: [{key}].size", "[width, height]")
        else:
            size = 2 * K[:2, 2]
        name = tab.get("name", key)
        if not isinstance(name, str):
            raise CalibrationError(f"{path}: [{key}].name: expected a string, got {name!r}")
        names.append(name)
        Ks.append(K)
        Rs.append(rodrigues_to_matrix(torch.tensor(rvec)).numpy())
        ts.append(t)
        ds.append(d)
        ss.append(size)
    return _build(path, names, Ks, Rs, ts, ds, ss)


def write_toml(cams: Cameras, path: Path) -> None:
    import tomli_w

    cams = _check_cams(cams)
    names = _cam_names(cams)
    width = max(2, len(str(len(names))))
    rvecs = matrix_to_rodrigues(cams.R)
    doc: dict[str, Any] = {}
    for i, name in enumerate(names):
        doc[f"cam_{i + 1:0{width}d}"] = {
            "name": name,
            "size": [float(v) for v in cams.size[i]],
            "matrix": [[float(v) for v in row] for row in cams.K[i]],
            "distortions": [float(v) for v in cams.dist[i]],
            "rotation": [float(v) for v in rvecs[i]],
            "translation": [float(v) for v in cams.t[i]],
            "fisheye": False,
        }
    doc["metadata"] = {"adjusted": False, "error": 0.0}
    _write_atomic(path, lambda p: p.write_bytes(tomli_w.dumps(doc).encode()))


# ---- EasyMocap intri.yml / extri.yml ---------------------------------------------------------------------------------
def _easymocap_paths(path: Path) -> tuple[Path, Path]:
    folder = path if path.is_dir() else path.parent
    intri, extri = folder / "intri.yml", folder / "extri.yml"
    for p in (intri, extri):
        if not p.exists():
            raise CalibrationError(f"{p}: missing (EasyMocap calibration needs intri.yml and extri.yml in {folder})")
    return intri, extri


def _fs_open(path: Path):
    import cv2

    if path.stat().st_size == 0:
        raise CalibrationError(f"{path}: empty file (expected an OpenCV FileStorage YAML file)")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # SystemError: cv2 raising from its constructor
        raise CalibrationError(
            f"{path}: not a readable OpenCV FileStorage YAML file: {str(exc).strip().splitlines()[-1]}"
        ) from None
    if not fs.isOpened():
        raise CalibrationError(f"{path}: cannot open as OpenCV FileStorage YAML")
    return fs


def _fs_mat(fs, path: Path, key: str, sizes: Sequence[int]) -> np.ndarray:
    node = fs.getNode(key)
    if node.empty():
        raise CalibrationError(f"{path}: key {key!r} missing (expected an !!opencv-matrix)")
    m = node.mat()
    if m is None or m.size not in sizes:
        raise CalibrationError(
            f"{path}: key {key!r}: expected an !!opencv-matrix with {' or '.join(map(str, sizes))} values"
        )
    m = np.asarray(m, dtype=np.float64)
    if not np.isfinite(m).all():
        raise CalibrationError(f"{path}: key {key!r}: expected finite numbers")
    return m


def _fs_names(fs, path: Path) -> list[str]:
    node = fs.getNode("names")
    if node.empty() or not node.isSeq():
        raise CalibrationError(f'{path}: key \'names\' missing or not a sequence (expected names: ["1", "2", ...])')
    out = []
    for i in range(node.size()):
        item = node.at(i)
        out.append(item.string() if item.isString() else str(int(item.real())))
    return out


def read_easymocap(path: Path) -> Cameras:
    import cv2

    try:
        return _read_easymocap(path)
    except (cv2.error, SystemError) as exc:  # a hostile file can still trip OpenCV's parser on a node
        last = str(exc).strip().splitlines()[-1][:160] if str(exc).strip() else type(exc).__name__
        raise CalibrationError(f"{path}: not a readable EasyMocap calibration ({last})") from None


def _read_easymocap(path: Path) -> Cameras:
    intri, extri = _easymocap_paths(path)
    fi, fe = _fs_open(intri), _fs_open(extri)
    names = _fs_names(fi, intri)
    names_e = set(_fs_names(fe, extri))
    Ks, Rs, ts, ds, ss = [], [], [], [], []
    for name in names:
        if name not in names_e:
            raise CalibrationError(f"{extri}: camera {name!r} of {intri.name} missing from 'names'")
        K = _fs_mat(fi, intri, f"K_{name}", (9,)).reshape(3, 3)
        d = _fs_mat(fi, intri, f"dist_{name}", (4, 5)).ravel()
        d = np.concatenate([d, np.zeros(5 - d.size)])
        hn, wn = fi.getNode(f"H_{name}"), fi.getNode(f"W_{name}")
        size = np.array([wn.real(), hn.real()]) if not hn.empty() and not wn.empty() else 2 * K[:2, 2]
        if not fe.getNode(f"Rot_{name}").empty():
            R = _fs_mat(fe, extri, f"Rot_{name}", (9,)).reshape(3, 3)
        else:
            rvec = _fs_mat(fe, extri, f"R_{name}", (3,)).ravel()
            R = rodrigues_to_matrix(torch.tensor(rvec)).numpy()
        t = _fs_mat(fe, extri, f"T_{name}", (3,)).ravel()
        Ks.append(K), Rs.append(R), ts.append(t), ds.append(d), ss.append(size)
    fi.release(), fe.release()
    return _build(intri, names, Ks, Rs, ts, ds, ss)


def write_easymocap(cams: Cameras, path: Path) -> None:
    import cv2

    cams = _check_cams(cams)
    folder = path if path.suffix == "" else path.parent
    folder.mkdir(parents=True, exist_ok=True)
    names = _cam_names(cams)
    rvecs = matrix_to_rodrigues(cams.R).numpy()

    def write(kind: str, p: Path) -> None:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        fs.startWriteStruct("names", cv2.FileNode_SEQ)
        for n in names:
            fs.write("", n)
        fs.endWriteStruct()
        for i, n in enumerate(names):
            if kind == "intri":
                fs.write(f"K_{n}", cams.K[i].numpy())
                fs.write(f"dist_{n}", cams.dist[i].numpy().reshape(1, 5))
                fs.write(f"H_{n}", int(round(float(cams.size[i, 1]))))
                fs.write(f"W_{n}", int(round(float(cams.size[i, 0]))))
            else:
                fs.write(f"R_{n}", rvecs[i].reshape(3, 1))
                fs.write(f"Rot_{n}", cams.R[i].numpy())
                fs.write(f"T_{n}", cams.t[i].numpy().reshape(3, 1))
        fs.release()
        # OpenCV 5 writes "%YAML 1.2"; EasyMocap's files (OpenCV 4) start "%YAML:1.0", which both versions read
        lines = p.read_text().splitlines(keepends=True)
        if lines and lines[0].startswith("%YAML"):
            lines[0] = "%YAML:1.0\n"
        p.write_text("".join(lines))

    for kind in ("intri", "extri"):
        target = folder / f"{kind}.yml"
        # cv2 picks the format from the suffix, so the temp file keeps .yml
        _write_atomic(target, lambda p, k=kind: write(k, p))


# ---- Qualisys .qca.txt -----------------------------------------------------------------------------------------------
_QUALISYS_VIDEO_MODELS = ("Miqus Video", "Miqus Video UnderWater", "none")


def read_qualisys(path: Path, binning_factor: float = 1.0) -> Cameras:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise CalibrationError(f"{path}: not valid Qualisys XML (line {exc.position[0]}): {exc}") from None
    cams_xml = root.findall("cameras/camera")
    if root.tag != "calibration" or not cams_xml:
        raise CalibrationError(f"{path}: expected <calibration><cameras><camera ...> (a Qualisys .qca.txt export)")

    def num(el, attr: str, serial: str, tag: str) -> float:
        v = None if el is None else el.get(attr)
        if v is None:
            raise CalibrationError(f"{path}: camera {serial!r}: <{tag}> attribute {attr!r} missing")
        try:
            return float(v)
        except ValueError:
            raise CalibrationError(f"{path}: camera {serial!r}: <{tag} {attr}={v!r}>: expected a number") from None

    rx = np.diag([1.0, -1.0, -1.0])  # rotation by pi about the camera x axis
    entries = []
    for cam in cams_xml:
        serial = cam.get("serial", "?")
        if cam.get("model") not in _QUALISYS_VIDEO_MODELS:
            continue
        fov, intr, tr = cam.find("fov_video"), cam.find("intrinsic"), cam.find("transform")
        for el, tag in ((fov, "fov_video"), (intr, "intrinsic"), (tr, "transform")):
            if el is None:
                raise CalibrationError(f"{path}: camera {serial!r}: <{tag}> element missing")
        left, top = num(fov, "left", serial, "fov_video"), num(fov, "top", serial, "fov_video")
        w = (num(fov, "right", serial, "fov_video") - left + 1) / binning_factor
        h = (num(fov, "bottom", serial, "fov_video") - top + 1) / binning_factor
        q = lambda a: num(intr, a, serial, "intrinsic") / 64 / binning_factor  # noqa: E731
        dist = np.array(
            [q("radialDistortion1"), q("radialDistortion2"), q("tangentalDistortion1"), q("tangentalDistortion2"), 0.0]
        )
        K = np.array(
            [
                [q("focalLengthU"), 0.0, q("centerPointU") - left],
                [0.0, q("focalLengthV"), q("centerPointV") - top],
                [0, 0, 1.0],
            ]
        )
        Rq = np.array([[num(tr, f"r{i}{j}", serial, "transform") for j in (1, 2, 3)] for i in (1, 2, 3)]).T
        C = np.array([num(tr, a, serial, "transform") for a in ("x", "y", "z")]) / 1000.0
        R = Rq.T  # Qualisys world-centred perspective -> camera-centred
        t = -R @ C
        R, t = rx @ R, rx @ t
        entries.append((serial, K, R, t, dist, np.array([w, h])))
    if not entries:
        raise CalibrationError(f"{path}: no video camera (model one of {_QUALISYS_VIDEO_MODELS})")
    entries.sort(key=lambda e: natural_key(e[0]))
    names, Ks, Rs, ts, ds, ss = map(list, zip(*entries))
    return _build(path, names, Ks, Rs, ts, ds, ss)


# ---- official AdaFuse / Human3.6M dicts -----------------------------------------------------------------------------
def cameras_from_official(cams: dict | list, where: str = "cameras", scale: float = 0.001) -> Cameras:
    """Cameras from official dicts ``{name: {R, T, fx, fy, cx, cy, k, p}}`` or a list of them (T in mm by default)."""
    items = (
        list(cams.items())
        if isinstance(cams, dict)
        else [(c.get("name", str(i)) if isinstance(c, dict) else str(i), c) for i, c in enumerate(cams)]
    )
    if not items:
        raise CalibrationError(f"{where}: no cameras")
    items.sort(key=lambda kv: natural_key(str(kv[0])))
    Rs, Ts, fs, cs, ks, ps, sizes, names = [], [], [], [], [], [], [], []
    for name, c in items:
        at = f"{where}: camera {name!r}"
        if not isinstance(c, dict):
            raise CalibrationError(f"{at}: expected a dict with R, T, fx, fy, cx, cy, k, p")
        for req in ("R", "T"):
            if req not in c:
                raise CalibrationError(f"{at}: key {req!r} missing (expected R, T, fx, fy, cx, cy, k, p)")
        Rs.append(_num_array(c["R"], (3, 3), f"{at}.R", "a 3x3 rotation"))
        Ts.append(_num_array(np.ravel(c["T"]), (3,), f"{at}.T", "the camera centre (3 numbers)"))
        if "fx" in c:
            for req in ("fy", "cx", "cy"):
                if req not in c:
                    raise CalibrationError(f"{at}: key {req!r} missing (expected R, T, fx, fy, cx, cy, k, p)")
            fs.append(np.array([_number(c["fx"], f"{at}.fx"), _number(c["fy"], f"{at}.fy")]))
            cs.append(np.array([_number(c["cx"], f"{at}.cx"), _number(c["cy"], f"{at}.cy")]))
        elif "f" in c and "c" in c:
            fs.append(_num_array(np.ravel(c["f"]), (2,), f"{at}.f", "fx, fy"))
            cs.append(_num_array(np.ravel(c["c"]), (2,), f"{at}.c", "cx, cy"))
        else:
            raise CalibrationError(f"{at}: keys 'fx', 'fy', 'cx', 'cy' (or 'f', 'c') missing")
        if not (fs[-1] > 0).all():  # before the K check, which would only say "singular"
            raise CalibrationError(f"{at}: focal length ({fs[-1][0]:g}, {fs[-1][1]:g}) px must be > 0")
        ks.append(_num_array(np.ravel(c.get("k", [0, 0, 0])), (3,), f"{at}.k", "radial k1, k2, k3"))
        ps.append(_num_array(np.ravel(c.get("p", [0, 0])), (2,), f"{at}.p", "tangential p1, p2"))
        if "size" in c:
            sizes.append(_num_array(c["size"], (2,), f"{at}.size", "[width, height]"))
        elif "width" in c and "height" in c:
            sizes.append(np.array([_number(c["width"], f"{at}.width"), _number(c["height"], f"{at}.height")]))
        else:
            sizes.append(2 * cs[-1])
        names.append(str(c.get("name", name)))
    try:
        return cameras_from_h36m(
            torch.tensor(np.stack(Rs)),
            torch.tensor(np.stack(Ts)),
            torch.tensor(np.stack(fs)),
            torch.tensor(np.stack(cs)),
            torch.tensor(np.stack(ks)),
            torch.tensor(np.stack(ps)),
            torch.tensor(np.stack(sizes)),
            names,
            scale,
        )
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {exc}") from None


def cameras_to_official(cams: Cameras, scale: float = 0.001) -> dict[str, dict]:
    """Inverse of ``cameras_from_official`` (T in millimetres for the default ``scale``)."""
    cams = _check_cams(cams)
    R, T = extrinsics_to_h36m(cams.R, cams.t, scale)
    out = {}
    for i, name in enumerate(_cam_names(cams)):
        out[name] = {
            "name": name,
            "R": cams.R[i].tolist(),
            "T": [[v] for v in T[i].tolist()],
            "fx": float(cams.K[i, 0, 0]),
            "fy": float(cams.K[i, 1, 1]),
            "cx": float(cams.K[i, 0, 2]),
            "cy": float(cams.K[i, 1, 2]),
            "k": [[float(cams.dist[i, j])] for j in (0, 1, 4)],
            "p": [[float(cams.dist[i, j])] for j in (2, 3)],
            "size": cams.size[i].tolist(),
        }
    return out


def read_official(path: Path) -> Cameras:
    try:
        data = json.loads(_read_text(path, "a JSON calibration"))
    except RecursionError:
        raise CalibrationError(f"{path}: JSON nested too deeply") from None
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: not valid JSON (line {exc.lineno}): {exc.msg}") from None
    if isinstance(data, dict) and "cameras" in data and isinstance(data["cameras"], (dict, list)):
        data = data["cameras"]
    if not isinstance(data, (dict, list)):
        raise CalibrationError(f"{path}: expected {{name: {{R, T, fx, fy, cx, cy, k, p}}}} or a list of such dicts")
    return cameras_from_official(data, where=str(path))


def write_official(cams: Cameras, path: Path) -> None:
    text = json.dumps(cameras_to_official(cams), indent=1)
    _write_atomic(path, lambda p: p.write_text(text))


# ---- dispatch --------------------------------------------------------------------------------------------------------
def detect_format(path: str | Path) -> str:
    """One of ``FORMATS`` for ``path`` (by name, then by content); ``CalibrationError`` if unknown."""
    path = Path(path)
    name = path.name.lower()
    if path.is_dir() or name in ("intri.yml", "extri.yml", "intri.yaml", "extri.yaml"):
        return "easymocap"
    if name.endswith(".qca.txt") or name.endswith(".qca"):
        return "qualisys"
    if name.endswith(".toml"):
        return "toml"
    if name.endswith(".json"):
        return "official"
    if path.is_file():
        head = path.read_bytes()[:200].lstrip()
        if head.startswith(b"%YAML"):
            return "easymocap"
        if head.startswith(b"<?xml") and b"<calibration" in path.read_bytes()[:2000]:
            return "qualisys"
    raise CalibrationError(
        f"{path}: unknown calibration format (expected .toml (Pose2Sim/anipose), a folder or intri.yml/extri.yml "
        "(EasyMocap), .qca.txt (Qualisys) or .json (official AdaFuse/Human3.6M dicts))"
    )


_READERS = {"toml": read_toml, "easymocap": read_easymocap, "qualisys": read_qualisys, "official": read_official}
_WRITERS = {"toml": write_toml, "easymocap": write_easymocap, "official": write_official}


def load_calibration(path: str | Path, format: str | None = None) -> Cameras:
    """Read a calibration file into ``Cameras`` of shape (V,) (float64, named), in the file's camera order.

    Every calibration passes ``check_cameras`` (focal > 0, size > 0, unique names, distinct centres, R a
    rotation, finite values); a malformed file raises ``CalibrationError`` naming the file and field.

    Args:
        path: the file (or, for EasyMocap, the folder holding intri.yml and extri.yml).
        format: one of ``FORMATS``; None: detected from the name and content.
    """
    path = Path(path)
    if not path.exists():
        raise CalibrationError(f"{path}: no such file or folder")
    fmt = format or detect_format(path)
    if fmt not in _READERS:
        raise CalibrationError(f"{path}: unknown format {fmt!r}, expected one of {FORMATS}")
    try:
        cams = _READERS[fmt](path)
    except CalibrationError:
        raise
    except (ValueError, TypeError, LookupError, AttributeError, OSError) as exc:
        # the readers check every field they know; this catches what a hostile file still finds, in one line
        # (LookupError: also an XML declaration naming an unknown encoding)
        msg = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise CalibrationError(f"{path}: not a readable {fmt} calibration ({msg})") from None
    return check_cameras(cams, path)


def save_calibration(cams: Cameras, path: str | Path, format: str | None = None) -> None:
    """Write ``cams`` (shape (V,)) atomically; the format follows the name (.toml, .json, intri.yml/extri.yml or a
    folder for EasyMocap). Writing Qualisys files is not supported."""
    path = Path(path)
    if format is None:
        name = path.name.lower()
        if name.endswith(".qca.txt"):
            raise CalibrationError(
                f"{path}: writing Qualisys .qca.txt is not supported (use .toml, .json or a folder for EasyMocap)"
            )
        if name.endswith(".toml"):
            format = "toml"
        elif name.endswith(".json"):
            format = "official"
        elif name in ("intri.yml", "extri.yml") or path.suffix == "":
            format = "easymocap"
        else:
            raise CalibrationError(
                f"{path}: cannot tell the format from the name (expected .toml, .json, intri.yml/extri.yml or a folder)"
            )
    if format not in _WRITERS:
        raise CalibrationError(f"{path}: cannot write format {format!r}; writable: {sorted(_WRITERS)}")
    _WRITERS[format](cams, path)


def describe(cams: Cameras) -> str:
    """A human-readable table of cameras (for ``adafuse calib show``)."""
    lines = [f"{len(_cam_names(cams))} cameras"]
    C = cams.centers()
    for i, name in enumerate(_cam_names(cams)):
        K = cams.K[i]
        lines.append(
            f"  {name}: size {int(cams.size[i, 0])}x{int(cams.size[i, 1])}  f ({K[0, 0]:.2f}, {K[1, 1]:.2f})"
            f"  c ({K[0, 2]:.2f}, {K[1, 2]:.2f})  dist [{', '.join(f'{v:.3g}' for v in cams.dist[i].tolist())}]"
            f"  centre ({', '.join(f'{v:.3f}' for v in C[i].tolist())}) m"
        )
    if len(C) >= 2:
        d = (C.unsqueeze(0) - C.unsqueeze(1)).norm(dim=-1)
        lines.append(
            f"  baselines: min {d[d > 0].min():.3f} m, max {d.max():.3f} m"
            if bool((d > 0).any())
            else "  baselines: all zero"
        )
    return "\n".join(lines)
