"""The pose solver and reference BVH writer through the Python module."""
import numpy as np
import pytest


@pytest.fixture(scope="module")
def joints(fixture_path):
    return np.load(fixture_path("012314_new_joints.npy"))


def test_solve_and_forward_kinematics_round_trip(moddm_native, joints):
    root, quats = moddm_native.solve_pose(joints)
    assert root.shape == (len(joints), 3) and root.dtype == np.float64
    assert quats.shape == (len(joints), 22, 4) and quats.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-12)
    # Sign continuity: consecutive quaternions of a bone never point into opposite hemispheres.
    assert (np.sum(quats[1:] * quats[:-1], axis=-1) >= 0).all()
    back = moddm_native.forward_kinematics(root, quats)
    assert np.abs(back - joints).max() < 5e-6


def test_custom_rest_pose(moddm_native, joints):
    rest = np.array(moddm_native.REFERENCE_REST_POSITIONS)
    # T-pose arms: the same bone lengths pointing sideways.
    for shoulder, elbow, wrist, side in ((16, 18, 20, 1.0), (17, 19, 21, -1.0)):
        upper = np.linalg.norm(rest[elbow] - rest[shoulder])
        lower = np.linalg.norm(rest[wrist] - rest[elbow])
        rest[elbow] = rest[shoulder] + [side * upper, 0, 0]
        rest[wrist] = rest[elbow] + [side * lower, 0, 0]
    root, quats = moddm_native.solve_pose(joints, rest)
    assert np.abs(moddm_native.forward_kinematics(root, quats, rest) - joints).max() < 5e-6
    # On the reference rest the same rotations put the arms elsewhere.
    assert np.abs(moddm_native.forward_kinematics(root, quats) - joints).max() > 0.1


def test_pelvis_yaw_is_recovered(moddm_native):
    rest = np.array(moddm_native.REFERENCE_REST_POSITIONS)
    # Turned 90 degrees about +Y: x -> -z, z -> x.
    turned = np.stack([rest[:, 2], rest[:, 1], -rest[:, 0]], axis=-1)[None]
    _, quats = moddm_native.solve_pose(turned)
    half = np.sqrt(0.5)
    np.testing.assert_allclose(np.abs(quats[0, 0]), [half, 0, half, 0], atol=1e-9)
    np.testing.assert_allclose(np.abs(quats[0, 1:, 0]), 1.0, atol=1e-9)


def test_bad_input_raises(moddm_native, joints):
    with pytest.raises(ValueError, match="22, 3"):
        moddm_native.solve_pose(joints[:, :21])
    bad = joints.copy()
    bad[3, 5, 1] = np.nan
    with pytest.raises(ValueError, match="frame 3"):
        moddm_native.solve_pose(bad)
    with pytest.raises(ValueError, match="rest positions"):
        moddm_native.solve_pose(joints, np.zeros((21, 3)))


def test_write_reference_bvh(moddm_native, joints, tmp_path):
    path = tmp_path / "clip.bvh"
    moddm_native.write_reference_bvh(str(path), joints, fps=20)
    text = path.read_text()
    assert text.startswith("HIERARCHY\nROOT pelvis")
    assert f"Frames: {len(joints)}" in text and "Frame Time: 0.05" in text
    for name in moddm_native.JOINT_NAMES[1:]:
        assert f"JOINT {name}\n" in text
    assert text.count("End Site") == 5
