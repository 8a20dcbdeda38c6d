"""Outputs are atomic, interrupts leave the old file and exit 130, the viewer listens on loopback only."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import make_episode

from tacumi_transfer._atomic import atomic_path, stale_parts
from tacumi_transfer.cli.main import main
from tacumi_transfer.episode import write_episode

REPO = Path(__file__).resolve().parents[1]


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_regression_a_writer_killed_mid_write_leaves_a_part_file_that_the_next_write_removes(tmp_path):
    target = tmp_path / "out.h5"
    dead = tmp_path / f".out.h5.{_dead_pid()}.abcd1234.part"
    legacy = tmp_path / ".out.h5.k3j2h1.part"  # the earlier naming, without a PID
    alive = tmp_path / f".out.h5.{os.getppid()}.efgh5678.part"  # a live writer's file is not ours to delete
    other = tmp_path / f".other.h5.{_dead_pid()}.abcd1234.part"
    for p in (dead, legacy, alive, other):
        p.write_bytes(b"half")
    assert set(stale_parts(target)) == {dead, legacy}
    write_episode(target, make_episode(duration=0.5))
    assert not dead.exists() and not legacy.exists()
    assert alive.exists() and other.exists()


def test_regression_ctrl_c_during_an_hdf5_write_keeps_the_old_file_and_raises(tmp_path):
    target = tmp_path / "out.h5"
    write_episode(target, make_episode(duration=0.5))
    before = target.read_bytes()
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            with h5py.File(tmp, "w") as f:
                f.create_dataset("a", data=np.zeros(1000))
                os.kill(os.getpid(), signal.SIGINT)  # arrives inside h5py, which would swallow it
                f.create_dataset("b", data=np.zeros(1000))
    assert target.read_bytes() == before
    assert not list(tmp_path.glob(".*.part"))
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def _start_cli(args, tmp_path, path_before=()):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([*map(str, path_before), str(REPO)]))
    return subprocess.Popen([sys.executable, "-m", "tacumi_transfer", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, cwd=tmp_path, text=True)


def _wait_for_mapping(proc, name: str, timeout_s: float = 30.0) -> bool:
    """Wait until process ``proc`` has mapped a library whose path contains ``name`` (it is importing it)."""
    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        try:
            if name in Path(f"/proc/{proc.pid}/maps").read_text():
                return True
        except OSError:
            return False
        time.sleep(0.002)
    return False


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="watches the start-up through Linux /proc")
@pytest.mark.parametrize("library", ["numpy", "h5py"])
def test_ctrl_c_during_start_up_exits_130_with_one_line(tmp_path, library):
    """Regression: an interrupt while numpy's C extension imports surfaced as an ImportError traceback."""
    proc = _start_cli(["info", "nothing.h5"], tmp_path)
    _wait_for_mapping(proc, library)  # the interpreter is up; our heavy imports are under way
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    lines = [line for line in err.splitlines() if line.strip() and "pybullet build" not in line]
    if proc.returncode == 2:  # start-up finished first: the file is missing, one line
        assert len(lines) == 1 and "no such file" in lines[0]
        return
    assert proc.returncode == 130, err
    assert lines == ["tacumi-transfer: interrupted"], err


def _tiny_dataset(folder: Path) -> Path:
    """Two 8-s synthetic handheld episodes, both in the train split, with their manifest, in ``folder``."""
    from tacumi_transfer.episode.manifest import DatasetManifest, ManifestEntry, write_manifest

    entries = []
    for i in range(2):
        write_episode(folder / f"handheld_{i:04d}.h5", make_episode(seed=i, duration=8.0))
        entries.append(ManifestEntry(file=f"handheld_{i:04d}.h5", split="train"))
    write_manifest(folder, DatasetManifest(task="cable_mounting", domain="handheld", episodes=entries))
    return folder


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="watches the import through Linux /proc")
def test_regression_python_m_exits_130_after_a_keyboardinterrupt_once_left_an_exec_string(tmp_path):
    """CI read -2 (killed by SIGINT) after "interrupted": a Ctrl-C that lands inside an ``exec`` of a string
    (namedtuple, dataclass creation during a lazy import) sets CPython's ``_Py_UnhandledKeyboardInterrupt``,
    and a ``-m`` run then kills itself with SIGINT whatever it exits with, unless a later exec of a string
    clears it. Here a sitecustomize's SIGINT handler raises the ``KeyboardInterrupt`` from inside an exec'd
    string, where the unlucky Ctrl-C landed, and the interrupted export must still exit 130."""
    pytest.importorskip("pyarrow")
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(textwrap.dedent("""\
        import signal

        def raise_inside_an_exec_string(signum, frame):
            exec("raise KeyboardInterrupt")

        signal.signal(signal.SIGINT, raise_inside_an_exec_string)
        """))
    (tmp_path / "data").mkdir()
    data = _tiny_dataset(tmp_path / "data")
    proc = _start_cli(["export", "lerobot", str(data), "--out", "lerobot"], tmp_path, path_before=[site])
    assert _wait_for_mapping(proc, "pyarrow", timeout_s=60.0), "the command never imported pyarrow"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.splitlines()[-1:] == ["tacumi-transfer: interrupted"] and "Traceback" not in err, err


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="watches the import through Linux /proc")
@pytest.mark.parametrize("command, library", [(["train", "{data}", "--out", "m.safetensors", "--epochs", "1",
                                                 "--modalities", "ft,pose"], "libtorch"),
                                                (["export", "lerobot", "{data}", "--out", "lerobot"], "pyarrow")],
                         ids=["train-torch", "export-pyarrow"])
@pytest.mark.parametrize("delay_s", [0.0, 0.05])
def test_ctrl_c_while_a_command_lazily_imports_a_c_extension_exits_130_with_one_line(tmp_path, command, library,
                                                                                     delay_s):
    if library == "pyarrow":
        pytest.importorskip("pyarrow")
    (tmp_path / "data").mkdir()
    data = _tiny_dataset(tmp_path / "data")
    proc = _start_cli([a.format(data=data) for a in command], tmp_path)
    assert _wait_for_mapping(proc, library, timeout_s=60.0), "the command never imported " + library
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip() and "pybullet build" not in line]
    assert proc.returncode == 130, err
    assert lines[-1:] == ["tacumi-transfer: interrupted"] and "Traceback" not in err, err
    assert not list(tmp_path.rglob(".*.part"))


def test_ctrl_c_during_synth_exits_130_and_leaves_no_partial_output(tmp_path):
    proc = _start_cli(["synth", "--out", "dataset", "--episodes", "2", "--no-camera"], tmp_path)
    time.sleep(6.0)  # past start-up, inside the simulation of the first demo
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "Exception ignored" not in err
    assert "tacumi-transfer: interrupted" in err.replace("\r", "\n").splitlines()
    assert not list(tmp_path.rglob(".*.part"))
    assert not (tmp_path / "dataset" / "manifest.yaml").exists()


def test_an_output_path_that_is_a_folder_is_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "out").mkdir()
    start = time.perf_counter()
    assert main(["train", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert main(["sync", "missing.h5", "--out", str(tmp_path / "out")]) == 2
    assert time.perf_counter() - start < 1.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("is a folder" in line for line in err)


def test_training_without_a_validation_split_reports_no_validation_accuracy(tmp_path, capsys):
    _tiny_dataset(tmp_path)
    assert main(["train", str(tmp_path), "--out", str(tmp_path / "m.safetensors"), "--epochs", "2",
                 "--modalities", "ft,pose", "--json"]) == 0
    import json

    result = json.loads(capsys.readouterr().out)
    assert result["best_val_accuracy"] is None and result["selected_by"] == "train_loss"


def test_regression_a_trigger_model_checkpoint_loads_back_with_its_own_classes(tmp_path):
    from test_segmentation import _ft_with_triggers

    from tacumi_transfer.conventions import TRIGGER_EVENTS
    from tacumi_transfer.segmentation.train import load_segmenter, save_segmenter
    from tacumi_transfer.segmentation.trigger_model import train_trigger_model, trigger_sequence

    t, w, intervals = _ft_with_triggers(1, 12.0)
    model, _ = train_trigger_model([trigger_sequence("a", t, w, intervals)], [], epochs=1)
    loaded = load_segmenter(save_segmenter(tmp_path / "trigger.safetensors", model))
    assert loaded.train_config.task == "trigger" and loaded.train_config.n_classes == len(TRIGGER_EVENTS)


# --- the viewer's server ------------------------------------------------------------------------------

def _listening_addresses(pid: int) -> set[tuple[str, int]]:
    """(address, port) of the TCP sockets process ``pid`` listens on, from /proc."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            link = os.readlink(fd)
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    found = set()
    for table, width in (("tcp", 8), ("tcp6", 32)):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state != "0A" or inode not in inodes:  # 0A: LISTEN
                continue
            addr_hex, port_hex = local.split(":")
            raw = bytes.fromhex(addr_hex)
            if width == 8:
                addr = socket.inet_ntop(socket.AF_INET, raw[::-1])
            else:
                addr = socket.inet_ntop(socket.AF_INET6, b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))
            found.add((addr, int(port_hex, 16)))
    return found


SERVER_SCRIPT = textwrap.dedent("""
    import os, sys, time
    from tacumi_transfer.viewer.server import _Terminated, exit_on_signals, loopback_server
    try:
        with exit_on_signals(), loopback_server() as (zmq_url, web_url):
            print(zmq_url, web_url, flush=True)
            while True:
                time.sleep(0.2)
    except _Terminated:
        print("stopped", flush=True)
""")


@pytest.mark.skipif(not Path("/proc/self/net/tcp").exists(), reason="reads listening sockets from Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_the_viewer_server_listens_on_loopback_only_and_ends_with_its_parent_on_a_signal(tmp_path, sig):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    parent = subprocess.Popen([sys.executable, "-c", SERVER_SCRIPT], stdout=subprocess.PIPE, text=True, env=env)
    try:
        line = parent.stdout.readline().split()
        assert line and line[1].startswith("http://127.0.0.1:"), line
        children = [int(p) for p in Path(f"/proc/{parent.pid}/task/{parent.pid}/children").read_text().split()]
        assert len(children) == 1
        server = children[0]
        addresses = _listening_addresses(server)
        assert addresses, "the server listens on nothing"
        assert {a for a, _ in addresses} == {"127.0.0.1"}, addresses
        parent.send_signal(sig)
        out, _ = parent.communicate(timeout=20)
        assert "stopped" in out and parent.returncode == 0
        deadline = time.time() + 10
        while Path(f"/proc/{server}").exists() and time.time() < deadline:
            status = Path(f"/proc/{server}/status").read_text() if Path(f"/proc/{server}").exists() else ""
            if "State:\tZ" in status:
                break
            time.sleep(0.1)
        assert not Path(f"/proc/{server}").exists() or "State:\tZ" in Path(f"/proc/{server}/status").read_text()
    finally:
        if parent.poll() is None:
            parent.kill()


def test_regression_json_stdout_carries_no_simulator_banner_while_python_stdout_points_at_stderr():
    # `demo --json` sends Python's stdout to stderr; the simulator's C-level "argv[0]=" went to
    # file descriptor 1 all the same, one line per simulated episode, ahead of the JSON
    code = textwrap.dedent("""
        import contextlib, sys
        from tacumi_transfer.sim.scene import CableWorld
        from tacumi_transfer.sim.board import sample_board_layout
        import numpy as np
        with contextlib.redirect_stdout(sys.stderr):
            CableWorld(sample_board_layout(np.random.default_rng(0)), settle_s=0.0).bc.disconnect()
            print("progress text")
        print('{"ok": true}')
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout == '{"ok": true}\n'
    assert "progress text" in out.stderr


@pytest.mark.parametrize("limit_kib", [0, 40])
def test_a_file_size_limit_mid_write_is_one_line_exit_2_with_no_partial_file(tmp_path, limit_kib):
    """``ulimit -f`` (EFBIG) stands in for a full disk (ENOSPC): the same errno path, without a small tmpfs.
    Python ignores SIGXFSZ, so the write fails with an OSError that h5py rewraps while closing the file."""
    import resource

    src = write_episode(tmp_path / "in.h5", make_episode(duration=3.0))
    before = src.read_bytes()
    out = tmp_path / "out" / "synced.h5"
    (tmp_path / "out").mkdir()
    limit = limit_kib * 1024

    def cap():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.run([sys.executable, "-m", "tacumi_transfer", "sync", str(src), "--out", str(out)],
                          capture_output=True, text=True, timeout=300, preexec_fn=cap, cwd=REPO)
    err = [line for line in proc.stderr.splitlines() if "pybullet build time" not in line]
    assert proc.returncode == 2, proc.stderr
    assert len(err) == 1 and str(out) in err[0] and "file-size limit" in err[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert list((tmp_path / "out").iterdir()) == []  # no output, no part file
    assert src.read_bytes() == before
    # Once space is back, the same command completes.
    assert main(["sync", str(src), "--out", str(out)]) == 0 and out.exists()


@pytest.mark.parametrize("code", ["ENOSPC", "EDQUOT", "EROFS"])
def test_a_storage_error_inside_an_atomic_write_is_one_input_error_and_leaves_nothing(tmp_path, code):
    """A full disk mid-write, as h5py reports it: a RuntimeError raised while closing, the OSError its context."""
    import errno

    from tacumi_transfer.errors import InputError

    target = tmp_path / "out.h5"
    target.write_bytes(b"old")
    with pytest.raises(InputError, match="cannot write the output") as exc:
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            try:
                raise OSError(getattr(errno, code), os.strerror(getattr(errno, code)))
            except OSError:
                raise RuntimeError(f"Can't decrement id ref count (errno = {getattr(errno, code)})") from None
    assert exc.value.file == str(target)
    assert target.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.h5"]


def test_an_error_that_is_not_about_storage_passes_through_an_atomic_write(tmp_path):
    with pytest.raises(ZeroDivisionError):
        with atomic_path(tmp_path / "out.h5"):
            raise ZeroDivisionError
    assert list(tmp_path.iterdir()) == []


def test_a_second_run_into_a_held_folder_is_refused_naming_the_holder(tmp_path, capsys):
    """Two runs into one output folder: the second sees the first's lock (a live process id) and stops."""
    from tacumi_transfer._atomic import LOCK_NAME
    from tacumi_transfer.errors import InputError
    from tacumi_transfer.pipeline.batch import run_batch
    from tacumi_transfer.pipeline.stages import RetimeStage

    src = write_episode(tmp_path / "in" / "a.h5", make_episode(duration=2.0))
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        out = tmp_path / "batch"
        out.mkdir()
        (out / LOCK_NAME).write_text(f"{holder.pid}\n")
        # the batch stage, as `tacumi-transfer retime FOLDER --out OUT` runs it
        with pytest.raises(InputError, match=f"another run \\(process {holder.pid}\\)"):
            run_batch("retime", RetimeStage(src), [src], out, progress=False)
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]  # nothing written beside the lock
    finally:
        holder.kill()
        holder.wait()


def test_a_lock_left_by_a_killed_run_is_taken_over_and_released(tmp_path):
    from tacumi_transfer._atomic import LOCK_NAME, folder_lock

    folder = tmp_path / "out"
    folder.mkdir()
    (folder / LOCK_NAME).write_text(f"{_dead_pid()}\n")
    with folder_lock(folder):
        assert (folder / LOCK_NAME).read_text().split()[0] == str(os.getpid())
        with folder_lock(folder):  # re-entrant in one process
            pass
        assert (folder / LOCK_NAME).exists()
    assert not (folder / LOCK_NAME).exists()
