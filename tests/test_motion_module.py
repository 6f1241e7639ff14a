"""The motion part of the compiled module: skeleton constants and the HumanML3D feature codec."""
import threading

import numpy as np
import pytest


@pytest.fixture(scope="module")
def motion(fixture_path):
    return (np.load(fixture_path("012314_new_joints.npy")),
            np.load(fixture_path("012314_new_joint_vecs.npy")))


def test_skeleton_constants(moddm_native):
    m = moddm_native
    assert len(m.JOINT_NAMES) == 22 and m.JOINT_NAMES[0] == "pelvis" and m.JOINT_NAMES[21] == "right_wrist"
    assert m.PARENTS[0] == -1 and all(0 <= p < j for j, p in enumerate(m.PARENTS) if j)
    assert m.KINEMATIC_CHAINS[3] == [9, 14, 17, 19, 21]
    assert (m.FPS, m.FRAMES_PER_TOKEN, m.FEATURE_DIM, m.MIN_FRAMES, m.MAX_FRAMES) == (20, 4, 263, 40, 196)
    layout = m.FEATURE_LAYOUT
    spans = sorted(layout.values())
    assert spans[0][0] == 0 and spans[-1][1] == 263
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:]))
    assert layout["ric"] == (4, 67) and layout["rot6d"] == (67, 193) and layout["foot_contact"] == (259, 263)
    rest = np.asarray(m.REFERENCE_REST_POSITIONS)
    assert rest.shape == (22, 3) and np.allclose(rest[0], 0)
    # Right hip -> knee is a pure -y bone of the reference length.
    assert np.allclose(rest[5] - rest[2], [0, -0.390188, 0])


def test_decoding_reproduces_fixture(moddm_native, motion):
    joints, features = motion
    decoded = moddm_native.features_to_joints(features)
    assert decoded.shape == (170, 22, 3) and decoded.dtype == np.float32
    assert np.abs(decoded - joints).max() < 1e-5


@pytest.mark.parametrize("retarget", [True, False])
def test_encoding_reproduces_fixture(moddm_native, motion, retarget):
    joints, features = motion
    encoded = moddm_native.joints_to_features(joints, retarget=retarget)
    assert encoded.shape == (169, 263) and encoded.dtype == np.float32
    err = np.abs(encoded[:90] - features[:90])
    assert err[:, 67:193].max() < 1e-4
    assert np.delete(err, np.s_[67:193], axis=1).max() < 1e-5


def test_any_float_layout_is_accepted(moddm_native, motion):
    joints, features = motion
    want = moddm_native.features_to_joints(features)
    as64 = moddm_native.features_to_joints(features.astype(np.float64))
    strided = moddm_native.features_to_joints(np.asfortranarray(features))
    every_other = moddm_native.features_to_joints(np.repeat(features, 2, axis=0)[::2])
    for got in (as64, strided, every_other):
        assert np.array_equal(got, want)
    flat = moddm_native.joints_to_features(joints.reshape(170, 66)[::-1][::-1])
    assert np.array_equal(flat, moddm_native.joints_to_features(joints))


def test_mirror(moddm_native, motion):
    joints, _ = motion
    mirrored = moddm_native.mirror_joints(joints)
    assert mirrored.shape == joints.shape
    assert np.allclose(mirrored[:, 20, 0], -joints[:, 21, 0])
    assert np.allclose(mirrored[:, 20, 1:], joints[:, 21, 1:])
    assert np.array_equal(moddm_native.mirror_joints(mirrored), joints)


def test_bad_input_is_a_clear_error(moddm_native, motion):
    joints, features = motion
    with pytest.raises(ValueError, match="263"):
        moddm_native.features_to_joints(features[:, :262])
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        moddm_native.joints_to_features(joints[:, :21])
    with pytest.raises(ValueError, match="at least 2"):
        moddm_native.joints_to_features(joints[:1])
    bad = features.copy()
    bad[3, 10] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        moddm_native.features_to_joints(bad)
    with pytest.raises(TypeError):
        moddm_native.features_to_joints("not an array")


def test_concurrent_calls_agree(moddm_native, motion):
    # The codec runs without the GIL; threads decoding at once all get the same answer.
    _, features = motion
    want = moddm_native.features_to_joints(features)
    results = [None] * 4

    def work(i):
        results[i] = moddm_native.features_to_joints(np.tile(features, (20, 1)))

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        assert r.shape == (3400, 22, 3) and np.array_equal(r[:170], want)
