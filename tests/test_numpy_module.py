"""Every function of the module that takes or returns NumPy arrays works with the NumPy of the Python running this
(1.x under Debian's 3.11, 2.x under the bpy 5.2 venv's 3.13): a pybind11 older than 2.12 raised ImportError at the
first array conversion under NumPy 2. The functions are found from their signatures, so a new one is not missed:
each is either called here or named with the test of another file that calls it (those files run under both
Pythons too)."""
import inspect
import os

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODEL = os.path.join(ROOT, "models", "default")
TEXT_ENCODER = os.environ.get("MODDM_TEXT_ENCODER") or os.path.join(ROOT, "models", "text_encoder")

# Array functions the other module test files exercise: name -> "file::test".
COVERED_ELSEWHERE = {
    "VqVae.encode": "test_vqvae_module.py::test_encode_decode_shapes_and_config",
    "VqVae.decode": "test_vqvae_module.py::test_encode_decode_shapes_and_config",
    "solve_pose": "test_pose_module.py::test_solve_and_forward_kinematics_round_trip",
    "forward_kinematics": "test_pose_module.py::test_solve_and_forward_kinematics_round_trip",
    "write_reference_bvh": "test_pose_module.py::test_write_reference_bvh",
    "features_to_joints": "test_motion_module.py::test_decoding_reproduces_fixture",
    "joints_to_features": "test_motion_module.py::test_encoding_reproduces_fixture",
    "mirror_joints": "test_motion_module.py::test_mirror",
    "Generator.generate": "test_generator_module.py::test_timeline_of_clauses_continuation_and_inbetweening",
    "Dataset.features": "test_dataset_module.py::test_reads_a_split_in_order_with_features_joints_captions_and_sources",
    "Dataset.joints": "test_dataset_module.py::test_reads_a_split_in_order_with_features_joints_captions_and_sources",
    "Dataset.mean": "test_dataset_module.py::test_reads_a_split_in_order_with_features_joints_captions_and_sources",
    "Dataset.std": "test_dataset_module.py::test_reads_a_split_in_order_with_features_joints_captions_and_sources",
}
CALLED_HERE = {"pin_feet", "splice_motion", "read_motion_features", "Rig.pose", "Rig.solve_rest", "Generator.joints",
               "SentenceEncoder.encode", "SentenceEncoder.token_features"}


def array_functions(module):
    """Qualified names of the module's functions, methods and properties whose signature has an ndarray."""
    found = set()

    def visit(owner, prefix):
        for name, member in vars(owner).items():
            if inspect.isclass(member) and member.__module__ == module.__name__:
                visit(member, prefix + name + ".")
            doc = (member.fget.__doc__ if isinstance(member, property) else getattr(member, "__doc__", None)) or ""
            if callable(member) or isinstance(member, property):
                if "numpy.ndarray" in doc and not name.startswith("__"):
                    found.add(prefix + name)
    visit(module, "")
    return found


def test_every_array_function_is_covered(moddm_native):
    print(f"NumPy {np.__version__}")
    found = array_functions(moddm_native)
    assert found == set(COVERED_ELSEWHERE) | CALLED_HERE, (
        f"not covered: {sorted(found - set(COVERED_ELSEWHERE) - CALLED_HERE)}; "
        f"no longer array functions: {sorted((set(COVERED_ELSEWHERE) | CALLED_HERE) - found)}")
    for name, where in COVERED_ELSEWHERE.items():
        path, test = where.split("::")
        with open(os.path.join(ROOT, "tests", path)) as f:
            assert f"def {test}(" in f.read(), f"{name}: {where} does not exist"


@pytest.fixture(scope="module")
def motion(moddm_native, fixture_path):
    features = np.load(fixture_path("012314_new_joint_vecs.npy"))[:40]
    return features, moddm_native.features_to_joints(features).astype(np.float64)


def test_pin_feet(moddm_native, motion):
    _, joints = motion
    contacts = np.zeros((len(joints), 4))
    contacts[:10] = 1.0
    pinned = moddm_native.pin_feet(joints, contacts)
    assert pinned.shape == joints.shape and pinned.dtype == np.float64
    np.testing.assert_allclose(pinned[:, 0], joints[:, 0])  # the pelvis stays
    with pytest.raises(ValueError):
        moddm_native.pin_feet(joints, contacts[:, :3])


def test_splice_motion(moddm_native, motion):
    _, joints = motion
    spliced = moddm_native.splice_motion(joints, before=joints[:12], blend=4)
    assert spliced.shape == joints.shape
    np.testing.assert_allclose(spliced[:8], joints[:8])


def test_read_motion_features(moddm_native, motion, tmp_path):
    features, _ = motion
    path = tmp_path / "clip.npy"
    np.save(path, features.astype(np.float32))
    read = moddm_native.read_motion_features(str(path))
    assert read.dtype == np.float32
    np.testing.assert_allclose(read, features, atol=1e-6)


def test_reference_rig_pose_and_rest(moddm_native, motion):
    _, joints = motion
    rig = moddm_native.Rig.reference()
    assert rig.solve_rest.shape == (22, 3)
    pose = rig.pose(joints, np.zeros((len(joints), 4)))
    assert all(np.asarray(q).shape == (len(joints), 4) for q in pose["rotations"])
    np.testing.assert_allclose(pose["joints"], joints, atol=1e-6)


def test_generator_joints(moddm_native):
    if not os.path.exists(os.path.join(MODEL, "diffusion.json")):
        pytest.skip(f"no shipped model at {MODEL}")
    generator = moddm_native.Generator(MODEL)
    features = generator.generate("a person walks forward", seconds=2.0, seed=1, steps=2)[0]
    joints = generator.joints(features)
    assert joints.shape == (len(features), 22, 3) and joints.dtype == np.float32
    np.testing.assert_allclose(joints, moddm_native.features_to_joints(features), atol=1e-5)


def test_sentence_encoder(moddm_native):
    if not os.path.exists(os.path.join(TEXT_ENCODER, "sentence_encoder.json")):
        pytest.skip(f"no sentence encoder at {TEXT_ENCODER}: run scripts/fetch_text_encoder.py")
    encoder = moddm_native.SentenceEncoder(TEXT_ENCODER)
    embeddings = encoder.encode(["a person walks forward", "someone waves"])
    assert embeddings.shape == (2, 384) and embeddings.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(embeddings, axis=1), 1.0, atol=1e-5)
    features = encoder.token_features("a person walks forward")
    assert features.shape == (len(encoder.token_ids("a person walks forward")), 384)
