"""The embedded stand-in: MANO layout, closed outward mesh, rigging, PCA/shape semantics, mirror, pickle."""

from __future__ import annotations

import hashlib
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch
import trimesh

from ev2hands.hands import standin
from ev2hands.hands.layer import load_hand_model
from ev2hands.hands.standin import (
    MANO_PARENTS,
    closed_faces,
    standin_params,
    standin_tip_vertex_ids,
    write_standin_pickle,
)
from tests.hands.conftest import edge_triangle_crossings

LAYOUT = {
    "v_template": (778, 3),
    "f": (1538, 3),
    "J_regressor": (16, 778),
    "J": (16, 3),
    "weights": (778, 16),
    "kintree_table": (2, 16),
    "shapedirs": (778, 3, 10),
    "posedirs": (778, 3, 135),
    "hands_components": (45, 45),
    "hands_mean": (45,),
    "hands_coeffs": (1554, 45),
}


@pytest.mark.parametrize("side", ["right", "left"])
def test_layout_matches_mano(side: str) -> None:
    p = standin_params(side)
    assert set(LAYOUT) | {"bs_style", "bs_type"} == set(p)
    for key, shape in LAYOUT.items():
        assert p[key].shape == shape, key
    assert p["f"].dtype == np.uint32 and p["kintree_table"].dtype == np.int64
    parents = p["kintree_table"][0]
    assert parents[0] == 4294967295 and np.array_equal(parents[1:], MANO_PARENTS[1:])
    np.testing.assert_allclose(p["weights"].sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(p["J_regressor"].sum(1), 1.0, atol=1e-12)
    assert (p["weights"] >= 0).all() and (p["J_regressor"] >= 0).all()
    np.testing.assert_allclose(p["J"], p["J_regressor"] @ p["v_template"], atol=1e-12)
    comps = p["hands_components"]
    np.testing.assert_allclose(comps @ comps.T, np.eye(45), atol=1e-10)
    assert np.abs(p["hands_mean"]).max() < 0.5 and np.abs(p["hands_mean"]).max() > 0.01


@pytest.mark.parametrize("side", ["right", "left"])
def test_closed_mesh_is_watertight_genus0_outward_and_not_self_intersecting(side: str) -> None:
    p = standin_params(side)
    faces = closed_faces(side)
    assert faces.shape == (1552, 3)
    mesh = trimesh.Trimesh(p["v_template"], faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.euler_number == 2
    assert mesh.volume > 1e-4  # positive signed volume: outward normals (~275 cm^3)
    open_mesh = trimesh.Trimesh(p["v_template"], p["f"].astype(np.int64), process=False)
    assert not open_mesh.is_watertight
    boundary = trimesh.grouping.group_rows(open_mesh.edges_sorted, require_count=1)
    assert len(boundary) == 16  # one 16-vertex wrist loop
    assert edge_triangle_crossings(p["v_template"], faces) == 0


def test_joint_order_and_hand_proportions() -> None:
    p = standin_params("right")
    j, v = p["J"], p["v_template"]
    tips = v[standin_tip_vertex_ids("right")]  # thumb, index, middle, ring, pinky
    wrist_to_middle_tip = np.linalg.norm(tips[2] - j[0])
    assert 0.18 <= wrist_to_middle_tip <= 0.20
    # MANO orientation: fingers along -x from the wrist, thumb toward +z, palm facing -y.
    assert (tips[1:, 0] < j[0, 0] - 0.12).all()
    assert tips[0, 2] > j[1, 2] + 0.03  # thumb tip radial (+z) of the index MCP
    assert j[1, 2] > j[4, 2] > j[10, 2] > j[7, 2]  # index, middle, ring, pinky MCPs from +z to -z
    finger_len = {
        n: np.linalg.norm(tips[i] - j[m])
        for n, i, m in (("index", 1, 1), ("middle", 2, 4), ("ring", 3, 10), ("pinky", 4, 7))
    }
    assert finger_len["middle"] > finger_len["ring"] > finger_len["index"] > finger_len["pinky"]
    normals = trimesh.Trimesh(v, closed_faces("right"), process=False).vertex_normals
    palm = (np.abs(v[:, 0] - 0.05) < 0.01) & (np.abs(v[:, 2] - 0.005) < 0.01)
    assert normals[palm & (v[:, 1] < j[0, 1]), 1].mean() < -0.8  # palmar surface faces -y
    # Each tip vertex is the far end of its finger: the most distal vertex near its DIP / IP joint.
    for tip_id, dip in zip(standin_tip_vertex_ids("right"), (15, 3, 6, 12, 9)):
        axis = (v[tip_id] - j[dip]) / np.linalg.norm(v[tip_id] - j[dip])
        near = np.linalg.norm(v - j[dip], axis=1) < 0.03
        assert np.argmax(np.where(near, (v - j[dip]) @ axis, -np.inf)) == tip_id


def test_left_is_exact_mirror_of_right() -> None:
    r, l = standin_params("right"), standin_params("left")
    mx = np.array([-1.0, 1.0, 1.0])
    np.testing.assert_array_equal(l["v_template"], r["v_template"] * mx)
    np.testing.assert_array_equal(l["f"], r["f"][:, ::-1])
    np.testing.assert_array_equal(l["weights"], r["weights"])
    sign = np.tile([1.0, -1.0, -1.0], 15)
    np.testing.assert_array_equal(l["hands_components"], r["hands_components"] * sign)
    np.testing.assert_array_equal(l["hands_mean"], r["hands_mean"] * sign)
    kw = {"use_pca": False, "flat_hand_mean": True, "dtype": torch.float64}
    right, left = load_hand_model("right", **kw), load_hand_model("left", **kw)
    torch.manual_seed(0)
    go = torch.randn(4, 3, dtype=torch.float64)
    pose = 0.5 * torch.randn(4, 45, dtype=torch.float64)
    betas = torch.randn(4, 10, dtype=torch.float64)
    mirror = torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)
    a = right(global_orient=go, hand_pose=pose, betas=betas)
    b = left(global_orient=go * mirror, hand_pose=(pose.view(4, 15, 3) * mirror).view(4, 45), betas=betas)
    mx_t = torch.tensor(mx)
    torch.testing.assert_close(b.vertices, a.vertices * mx_t, atol=1e-12, rtol=0)
    torch.testing.assert_close(b.joints, a.joints * mx_t, atol=1e-12, rtol=0)
    # With PCA and hands_mean, the *same* coefficients give the mirrored hand (both bases are mirrored).
    pca_right = load_hand_model("right", dtype=torch.float64)
    pca_left = load_hand_model("left", dtype=torch.float64)
    coeffs = torch.randn(4, 6, dtype=torch.float64)
    a = pca_right(global_orient=go, hand_pose=coeffs, betas=betas)
    b = pca_left(global_orient=go * mirror, hand_pose=coeffs, betas=betas)
    torch.testing.assert_close(b.vertices, a.vertices * mx_t, atol=1e-12, rtol=0)
    # Left normals stay outward.
    assert trimesh.Trimesh(l["v_template"], closed_faces("left"), process=False).volume > 1e-4


def _tips(out) -> torch.Tensor:
    return out.joints[:, [4, 8, 12, 16, 20]]


def test_pca_components_curl_and_spread() -> None:
    model = load_hand_model("right", "standin", num_pca_comps=10, flat_hand_mean=True, dtype=torch.float64)
    rest = model()
    coeff = torch.zeros(2, 10, dtype=torch.float64)
    coeff[0, 0] = 3.0  # curl
    coeff[1, 1] = 2.0  # spread
    out = model(hand_pose=coeff)
    wrist = rest.joints[0, 0]
    rest_dist = (_tips(rest)[0, 1:] - wrist).norm(dim=-1)
    curl_dist = (_tips(out)[0, 1:] - wrist).norm(dim=-1)
    assert (curl_dist < rest_dist - 0.03).all()  # fingertips come toward the wrist
    assert (_tips(out)[0, 1:, 1] < _tips(rest)[0, 1:, 1] - 0.03).all()  # ... on the palm side (-y)
    spread = (_tips(out)[1, 1] - _tips(out)[1, 4]).norm()
    assert spread > (_tips(rest)[0, 1] - _tips(rest)[0, 4]).norm() + 0.02
    curled = out.vertices[0].numpy()
    assert (
        edge_triangle_crossings(curled, closed_faces("right")) == 0
    )  # a strong curl stays free of self-intersections


def test_shape_components_change_size_and_proportions() -> None:
    model = load_hand_model("right", dtype=torch.float64)
    betas = torch.zeros(3, 10, dtype=torch.float64)
    betas[1, 0] = 2.0
    betas[2, 1] = 2.0
    out = model(betas=betas)
    length = (out.joints[:, 12] - out.joints[:, 0]).norm(dim=-1)  # wrist -> middle tip
    assert length[1] > length[0] * 1.08  # beta0 scales the hand
    finger = (out.joints[:, 12] - out.joints[:, 9]).norm(dim=-1)
    palm = (out.joints[:, 9] - out.joints[:, 0]).norm(dim=-1)
    assert finger[2] > finger[0] * 1.1 and torch.isclose(palm[2], palm[0], atol=2e-3)  # beta1: fingers
    moved = (out.vertices[1:] - out.vertices[:1]).norm(dim=-1).amax(dim=1)
    assert (moved > 0.004).all()
    per_component = np.abs(standin_params("right")["shapedirs"]).max(axis=(0, 1))
    assert (per_component > 1e-3).all()


def test_generation_is_deterministic() -> None:
    first = standin._build_right.__wrapped__()
    second = standin._build_right.__wrapped__()
    np.testing.assert_array_equal(first["v_template"], second["v_template"])
    np.testing.assert_array_equal(first["f"], second["f"])
    np.testing.assert_array_equal(first["weights"], second["weights"])
    np.testing.assert_array_equal(standin._pca_basis(first)[0], standin._pca_basis(second)[0])


def test_generation_is_identical_across_processes() -> None:
    """Same bytes in a fresh interpreter with another hash seed (no dependence on set/dict order)."""
    code = (
        "import hashlib, numpy as np\n"
        "from ev2hands.hands.standin import standin_params\n"
        "h = hashlib.sha256()\n"
        "for side in ('right', 'left'):\n"
        "    p = standin_params(side)\n"
        "    for k in sorted(p):\n"
        "        if isinstance(p[k], np.ndarray): h.update(np.ascontiguousarray(p[k]).tobytes())\n"
        "print(h.hexdigest())\n"
    )
    digests = {
        subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "PYTHONHASHSEED": seed},
        ).stdout.strip()
        for seed in ("1", "12345")
    }
    here = hashlib.sha256()
    for side in ("right", "left"):
        p = standin_params(side)
        for k in sorted(p):
            if isinstance(p[k], np.ndarray):
                here.update(np.ascontiguousarray(p[k]).tobytes())
    assert digests == {here.hexdigest()}


def test_params_are_copies() -> None:
    a = standin_params("right")
    a["v_template"][:] = 0
    assert np.abs(standin_params("right")["v_template"]).max() > 0.05


def test_unknown_side_rejected() -> None:
    with pytest.raises(ValueError, match="side"):
        standin_params("middle")
    with pytest.raises(ValueError, match="side"):
        closed_faces("both")


def test_pickles_plain_and_chumpy_style(tmp_path) -> None:
    (tmp_path / "plain").mkdir()
    plain = write_standin_pickle(tmp_path / "plain", "right", chumpy_style=False)
    assert plain == tmp_path / "plain" / "MANO_RIGHT.pkl"
    with open(plain, "rb") as fh:
        data = pickle.load(fh, encoding="latin1")
    for key, shape in LAYOUT.items():
        assert np.asarray(data[key]).shape == shape
    chumpy_file = write_standin_pickle(tmp_path / "MANO_LEFT.pkl", "left")
    payload = chumpy_file.read_bytes()
    assert b"chumpy.ch\nCh" in payload and b"chumpy.reordering\nSelect" in payload
    assert b"scipy.sparse.csc\ncsc_matrix" in payload
    with pytest.raises((ModuleNotFoundError, ImportError)):
        pickle.loads(payload)  # needs chumpy (not installed) or our loader
