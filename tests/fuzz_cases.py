"""Property-based corruptions for the bad-input fuzz suite (``test_fuzz_bad_input.py``).

Each strategy draws one corruption of a valid input (an HDF5 episode, a calibration
session document, a segmenter checkpoint); :func:`run_cli` runs a command on it in-process
and classifies the outcome. The property every command must keep: it succeeds, or it
ends with exit status 2 and exactly one line on stderr -- never a traceback, never NaN in
``--json`` output.

``TACUMI_FUZZ_EXAMPLES`` sets the examples per test (default 40); ``TACUMI_FUZZ_TALLY``
names a JSON-lines file that receives one line per case (command, corruption, exit) for
the closing note's count.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from dataclasses import dataclass

import h5py
import numpy as np
from hypothesis import strategies as st

from tacumi_transfer.cli.main import main

EXAMPLES = int(os.environ.get("TACUMI_FUZZ_EXAMPLES", "40"))
NOISE = ("pybullet build time", "argv[0]=", "it/s]", "s/it]", "episode/s]", "%|")


@dataclass
class Outcome:
    code: int
    stderr: list[str]
    stdout: str


def run_cli(argv: list[str]) -> Outcome:
    """Run ``tacumi-transfer argv`` in-process; exceptions other than SystemExit propagate (a traceback)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's own exits
            code = exc.code
    lines = [line for line in err.getvalue().replace("\r", "\n").splitlines()
             if line.strip() and not any(n in line for n in NOISE)]
    return Outcome(code, lines, out.getvalue())


def strict_json(text: str):
    """Parse ``text`` as strict JSON (NaN/Infinity refused)."""
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def assert_clean(outcome: Outcome, what: str, *, json_out: bool = False) -> None:
    """The fuzz property: success, or exit 2 with one stderr line; ``--json`` output strict."""
    assert outcome.code in (0, 2), f"{what}: exit {outcome.code}, stderr {outcome.stderr[:3]}"
    if outcome.code == 2:
        assert len(outcome.stderr) == 1, f"{what}: {len(outcome.stderr)} stderr lines: {outcome.stderr[:4]}"
        assert outcome.stderr[0].startswith("tacumi-transfer: error: "), outcome.stderr[0]
    elif json_out:
        strict_json(outcome.stdout)


def tally(command: str, corruption: str, outcome: Outcome) -> None:
    path = os.environ.get("TACUMI_FUZZ_TALLY")
    if path:
        with open(path, "a") as fh:
            fh.write(json.dumps({"command": command, "corruption": corruption, "exit": outcome.code}) + "\n")


# --- HDF5 episode corruptions ---------------------------------------------------------------------

DATASET_OPS = ("nan", "inf", "scale_1000", "reverse", "empty", "drop_column", "strings", "delete", "truncate",
               "huge_declared", "int8", "scalar", "swap_two")
ATTR_VALUES = ("", "abc", "nan", "-1", "0", "1e300", "{", "[" * 200 + "]" * 200, "\udcff", "null", "[1, 2]")


def datasets_and_groups(path) -> tuple[list[str], list[str]]:
    ds, groups = [], [""]
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: (ds if isinstance(obj, h5py.Dataset) else groups).append(name))
    return ds, groups


def corrupt_dataset(f: h5py.File, name: str, op: str, draw_index: int) -> None:
    """Apply ``op`` to dataset ``name`` in the open file (replacing it where the shape changes)."""
    old = f[name]
    if old.size * old.dtype.itemsize > 1 << 26:  # an earlier step declared it huge: do not read it back
        data = np.zeros((1,) + tuple(old.shape[1:]), dtype=old.dtype)
    else:
        data = old[()]
    parent, leaf = name.rsplit("/", 1) if "/" in name else ("", name)
    group = f[parent] if parent else f

    def replace(new, **kwargs):
        del group[leaf]
        if new is None:
            group.create_dataset(leaf, **kwargs)
        else:
            group.create_dataset(leaf, data=new, **kwargs)

    flat_numeric = data.dtype.kind == "f" and data.size > 0
    if op in ("nan", "inf") and flat_numeric:
        data = data.copy()
        data.reshape(-1)[draw_index % data.size] = np.nan if op == "nan" else np.inf
        replace(data)
    elif op == "scale_1000" and data.dtype.kind in "fi" and data.size > 0:
        replace(np.asarray(data, dtype=float) * 1000.0)
    elif op == "reverse" and data.ndim >= 1 and len(data) > 1:
        replace(data[::-1].copy())
    elif op == "swap_two" and data.ndim >= 1 and len(data) > 2:
        data = data.copy()
        i = draw_index % (len(data) - 1)
        data[[i, i + 1]] = data[[i + 1, i]]
        replace(data)
    elif op == "empty" and data.ndim >= 1:
        replace(data[:0])
    elif op == "truncate" and data.ndim >= 1 and len(data) > 1:
        replace(data[: max(1, draw_index % len(data))])
    elif op == "drop_column" and data.ndim >= 2 and data.shape[-1] > 1:
        replace(data[..., :-1].copy())
    elif op == "strings":
        replace(np.array([b"x"] * max(1, len(data) if data.ndim else 1)))
    elif op == "delete":
        del group[leaf]
    elif op == "huge_declared" and data.ndim >= 1:
        shape = (max(len(data), 1) * 10 ** 6,) + tuple(data.shape[1:])
        replace(None, shape=shape, dtype=data.dtype if data.dtype.kind != "V" else "f8",
                chunks=(1,) + tuple(data.shape[1:]))
    elif op == "int8" and data.dtype.kind == "f":
        replace(np.asarray(np.clip(data, -100, 100), dtype=np.int8))
    elif op == "scalar":
        replace(np.float64(1.0))
    else:
        replace(np.zeros((0,)))  # the fallback corruption: a 1-D empty array where something else lived


def corrupt_attribute(f: h5py.File, group: str, value: str, key: str | None) -> None:
    obj = f[group] if group else f
    keys = sorted(obj.attrs.keys())
    target = key if key is not None or not keys else keys[len(value) % len(keys)]
    if target is None:
        target = "rate_hz"
    try:
        obj.attrs[target] = value
    except UnicodeEncodeError:  # a lone surrogate: store the raw bytes instead
        obj.attrs[target] = np.bytes_(b"\xff\xfe")


@st.composite
def episode_corruption(draw, datasets: list[str], groups: list[str]):
    """``(label, apply(f))``: one or two corruptions of a dataset or an attribute."""
    steps = []
    for _ in range(draw(st.integers(1, 2))):
        if draw(st.booleans()):
            name = draw(st.sampled_from(datasets))
            op = draw(st.sampled_from(DATASET_OPS))
            index = draw(st.integers(0, 10 ** 6))
            steps.append((f"{op}:{name}", lambda f, n=name, o=op, i=index: corrupt_dataset(f, n, o, i) if n in f
                          else None))
        else:
            group = draw(st.sampled_from(groups))
            value = draw(st.sampled_from(ATTR_VALUES))
            key = draw(st.sampled_from([None, "rate_hz", "schema_version", "extra", "stage", "units", "format"]))
            steps.append((f"attr:{group}/{key}={value[:8]!r}",
                          lambda f, g=group, v=value, k=key: corrupt_attribute(f, g, v, k) if (g in f or not g)
                          else None))
    label = " + ".join(s[0] for s in steps)

    def apply(f):
        for _, fn in steps:
            fn(f)

    return label, apply


# --- JSON document corruptions (calibration sessions) ------------------------------------------------

JSON_VALUES = (None, "abc", float("nan"), float("inf"), -1.0, 0.0, 1e12, [], {}, [[1, 2], [3]], True)


def json_paths(doc, prefix=()) -> list[tuple]:
    """Every path into a nested JSON document (dict keys, list indices)."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += json_paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):  # the first few entries stand for the rest
            out += json_paths(v, prefix + (i,))
    return out


def set_path(doc, path: tuple, value, delete: bool = False):
    if not path:
        return value
    node = doc
    for p in path[:-1]:
        node = node[p]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


@st.composite
def json_corruption(draw, doc):
    paths = json_paths(doc)
    path = draw(st.sampled_from(paths))
    if draw(st.booleans()) and path:
        return f"delete {path}", (path, None, True)
    value = draw(st.sampled_from(JSON_VALUES))
    return f"{path}={value!r}", (path, value, False)
