"""The module's data set reader (_moddm.Dataset), the one training and evaluation read prepared sets with."""
import numpy as np
import pytest


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory, fixture_path):
    """Three clips cut from the fixture in the layout `moddm prepare` writes, one of them a mirrored copy."""
    data = tmp_path_factory.mktemp("dataset")
    for name in ("new_joint_vecs", "new_joints", "texts"):
        (data / name).mkdir()
    features = np.load(fixture_path("012314_new_joint_vecs.npy"))
    joints = np.load(fixture_path("012314_new_joints.npy"))
    for clip, (a, b) in {"c0": (0, 60), "c1": (20, 120), "Mc0": (40, 170)}.items():
        np.save(data / "new_joint_vecs" / f"{clip}.npy", features[a:b])
        np.save(data / "new_joints" / f"{clip}.npy", joints[a:b + 1])
    (data / "texts" / "c0.txt").write_text("a person walks#a/DET person/NOUN walk/VERB#0.0#0.0\n")
    (data / "texts" / "c1.txt").write_text("a person waves#a/DET person/NOUN wave/VERB#0.0#0.0\n"
                                            "then turns#then/ADV turn/VERB#nan#nan\nand walks#and/CCONJ walk/VERB#1.5#3\n")
    (data / "texts" / "Mc0.txt").write_text("a person walks#a/DET person/NOUN walk/VERB#0.0#0.0\n")
    (data / "train.txt").write_text("c1\nc0\n\n")
    (data / "test.txt").write_text("Mc0\n")
    (data / "labels.tsv").write_text("id\tsource\tcontent\tstyle\tfirst_frame\tlast_frame\tdataset\n"
                                     "c0\tr0\twalk\thappy\t0\t60\tbandai\nc1\tr1\twave-right-hand\ttired\t20\t120\tcmu\n")
    for name in ("Mean.npy", "Std.npy"):
        (data / name).write_bytes(open(fixture_path(name), "rb").read())
    return data


def test_reads_a_split_in_order_with_features_joints_captions_and_sources(moddm_native, data_dir, fixture_path):
    train = moddm_native.Dataset(str(data_dir), "train")
    assert (len(train), train.ids, train.split) == (2, ["c1", "c0"], "train")
    assert moddm_native.read_split_ids(str(data_dir), "train") == ["c1", "c0"]
    features = np.load(fixture_path("012314_new_joint_vecs.npy"))
    assert train.features(0).dtype == np.float32
    np.testing.assert_array_equal(train.features(0), features[20:120].astype(np.float32))
    np.testing.assert_array_equal(train.features(-1), features[0:60].astype(np.float32))
    assert train.joints(1).shape == (61, 22, 3)
    np.testing.assert_allclose(train.joints(1), np.load(fixture_path("012314_new_joints.npy"))[0:61], atol=1e-6)
    captions = train.captions(0)
    assert [c["text"] for c in captions] == ["a person waves", "then turns", "and walks"]
    assert (captions[1]["start"], captions[1]["end"]) == (0.0, 0.0), "nan is the whole clip, as HumanML3D writes it"
    assert (captions[2]["start"], captions[2]["end"], captions[2]["tokens"]) == (1.5, 3.0, "and/CCONJ walk/VERB")
    assert [train.source(i) for i in range(2)] == ["cmu", "bandai"]
    assert train.mean.shape == train.std.shape == (263,)
    np.testing.assert_allclose(train.std, np.load(fixture_path("Std.npy")), rtol=1e-6)


def test_labels_fall_back_to_the_source_of_a_mirrored_copy(moddm_native, data_dir):
    assert moddm_native.Dataset(str(data_dir), "train").labels(0) == {"content": "wave-right-hand", "style": "tired"}
    test = moddm_native.Dataset(str(data_dir), "test", captions=False)
    assert test.labels(0) == {"content": "walk", "style": "happy"}
    assert test.captions(0) == []


def test_errors_name_the_file(moddm_native, data_dir):
    with pytest.raises(RuntimeError, match="missing split file .*val.txt"):
        moddm_native.Dataset(str(data_dir), "val")
    with pytest.raises(IndexError):
        moddm_native.Dataset(str(data_dir), "train").features(2)
    (data_dir / "ghost.txt").write_text("ghost\n")
    with pytest.raises(RuntimeError, match="clip 'ghost' listed in ghost.txt has no feature file"):
        moddm_native.Dataset(str(data_dir), "ghost")
