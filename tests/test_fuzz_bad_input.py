"""Fuzzed bad input: every reading command succeeds or says one line with exit 2.

Hypothesis draws corruptions of a small valid episode (datasets: NaN, inf, x1000, reversed,
emptied, truncated, re-typed, deleted, declared 10^6 times larger than stored; attributes:
junk strings, deep nesting, undecodable bytes), of calibration session documents and of a
segmenter checkpoint; each command that reads them is run on the result (see
``fuzz_cases.py`` for the property and the knobs).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from fuzz_cases import (
    EXAMPLES,
    assert_clean,
    datasets_and_groups,
    episode_corruption,
    json_corruption,
    run_cli,
    set_path,
    tally,
)
from helpers import make_episode
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tacumi_transfer.episode import write_episode

FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(scope="module")
def clean_episode(tmp_path_factory) -> Path:
    return write_episode(tmp_path_factory.mktemp("fuzz") / "clean.h5", make_episode(duration=2.0))


@pytest.fixture(scope="module")
def layout_of(clean_episode):
    return datasets_and_groups(clean_episode)


def _corrupted(tmp_path: Path, clean: Path, apply) -> Path:
    path = tmp_path / "case.h5"
    shutil.copy(clean, path)
    with h5py.File(path, "r+") as f:
        apply(f)
    return path


def test_every_fuzzed_episode_gives_info_validate_and_sync_a_clean_outcome(tmp_path_factory, clean_episode,
                                                                         layout_of):
    datasets, groups = layout_of

    @FUZZ
    @given(case=episode_corruption(datasets, groups))
    def check(case):
        label, apply = case
        tmp = tmp_path_factory.mktemp("case")
        path = _corrupted(tmp, clean_episode, apply)
        before = path.read_bytes()
        for argv in (["info", str(path), "--json"], ["validate", str(path)],
                     ["sync", str(path), "--out", str(tmp / "synced.h5"), "--json"]):
            outcome = run_cli(argv)
            tally(argv[0], label, outcome)
            assert_clean(outcome, f"{argv[0]} on {label}", json_out="--json" in argv)
        assert path.read_bytes() == before, "an input file was modified"
        assert not list(tmp.glob(".*.part")), "a temporary file was left behind"
        shutil.rmtree(tmp)

    check()


def test_a_nan_anywhere_in_a_stream_is_refused_by_validate_naming_the_stream(tmp_path_factory, clean_episode,
                                                                               layout_of):
    datasets, _ = layout_of
    floats = [d for d in datasets if d.startswith("streams/") and d.endswith("/data") and "image" not in d
              and "camera" not in d]

    @FUZZ
    @given(name=st.sampled_from(floats), index=st.integers(0, 10 ** 6))
    def check(name, index):
        tmp = tmp_path_factory.mktemp("nan")

        def put_nan(f):
            data = f[name][()].astype(float)
            data.reshape(-1)[index % data.size] = np.nan
            del f[name]
            f.create_dataset(name, data=data)

        path = _corrupted(tmp, clean_episode, put_nan)
        outcome = run_cli(["validate", str(path)])
        tally("validate", f"nan:{name}", outcome)
        assert outcome.code == 2 and len(outcome.stderr) == 1
        assert name.split("/")[1] + "/" + name.split("/")[2] in outcome.stderr[0]
        shutil.rmtree(tmp)

    check()


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    from tacumi_transfer.sim.calibration_sessions import write_calibration_sessions

    return write_calibration_sessions(tmp_path_factory.mktemp("sessions"), seed=3, n_pairs=12)


@pytest.mark.parametrize("command,key", [("board", "board_json"), ("ft", "ft_json"), ("pivot", "pivot_json"),
                                         ("tracker", "hand_eye_json")])
def test_every_fuzzed_calibration_document_gives_calibrate_a_clean_outcome(tmp_path_factory, sessions, command,
                                                                           key):
    source = Path(sessions[key])
    doc = json.loads(source.read_text())

    @FUZZ
    @given(case=json_corruption(doc))
    def check(case):
        label, (path, value, delete) = case
        tmp = tmp_path_factory.mktemp("doc")
        broken = set_path(json.loads(source.read_text()), path, value, delete)
        target = tmp / source.name
        target.write_text(json.dumps(broken))  # NaN/Infinity tokens too: a foreign writer's output
        outcome = run_cli(["calibrate", command, str(target), "--json"])
        tally(f"calibrate {command}", label, outcome)
        assert_clean(outcome, f"calibrate {command} on {label}", json_out=True)
        shutil.rmtree(tmp)

    check()


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A tiny trained segmenter checkpoint and a dataset to evaluate it on."""
    from tacumi_transfer.episode.manifest import DatasetManifest, ManifestEntry, write_manifest

    root = tmp_path_factory.mktemp("seg")
    entries = []
    for i, split in enumerate(("train", "val", "test")):
        write_episode(root / f"handheld_{i:04d}.h5", make_episode(seed=i, duration=8.0))
        entries.append(ManifestEntry(file=f"handheld_{i:04d}.h5", split=split))
    write_manifest(root, DatasetManifest(task="cable_mounting", domain="handheld", episodes=entries))
    out = root / "model.safetensors"
    outcome = run_cli(["train", str(root), "--out", str(out), "--epochs", "1", "--modalities", "ft,pose"])
    assert outcome.code == 0, outcome.stderr
    return root, out


CHECKPOINT_OPS = ("drop_tensor", "reshape", "nan", "meta_junk", "meta_drop", "truncate_file", "meta_value")


def test_every_fuzzed_checkpoint_gives_evaluate_a_clean_outcome(tmp_path_factory, checkpoint):
    from safetensors import safe_open
    from safetensors.torch import save_file

    dataset, clean = checkpoint
    with safe_open(str(clean), "pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    names = sorted(tensors)

    @FUZZ
    @given(op=st.sampled_from(CHECKPOINT_OPS), name=st.sampled_from(names), key=st.sampled_from(sorted(meta)),
           junk=st.sampled_from(["", "{", "[]", "null", '{"a": 1}', "nan", '"x"', "1e309"]))
    def check(op, name, key, junk):
        tmp = tmp_path_factory.mktemp("ckpt")
        target = tmp / "model.safetensors"
        t, m = dict(tensors), dict(meta)
        if op == "drop_tensor":
            del t[name]
        elif op == "reshape":
            t[name] = t[name].reshape(-1)[:-1].clone() if t[name].numel() > 1 else t[name].reshape(1, 1, 1)
        elif op == "nan":
            t[name] = t[name].clone().float()
            t[name].view(-1)[0] = float("nan")
        elif op == "meta_junk":
            m[key] = junk
        elif op == "meta_drop":
            del m[key]
        elif op == "meta_value":
            doc = json.loads(m[key]) if m[key][:1] in "{[" else m[key]
            if isinstance(doc, dict) and doc:
                doc[sorted(doc)[0]] = json.loads(junk) if junk not in ("", "{", "nan", "1e309") else junk
                m[key] = json.dumps(doc)
            else:
                m[key] = junk
        if op == "truncate_file":
            shutil.copy(clean, target)
            target.write_bytes(target.read_bytes()[: len(junk) * 40 + 8])
        else:
            save_file(t, str(target), metadata=m)
        outcome = run_cli(["evaluate", str(target), str(dataset), "--json"])
        tally("evaluate", f"{op}:{name if op in ('drop_tensor', 'reshape', 'nan') else key}", outcome)
        assert_clean(outcome, f"evaluate on {op} {name} {key} {junk!r}", json_out=True)
        if op in ("drop_tensor", "reshape", "truncate_file", "meta_drop"):
            assert outcome.code == 2, f"evaluate accepted a checkpoint with {op} ({name}, {key})"
        shutil.rmtree(tmp)

    check()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
