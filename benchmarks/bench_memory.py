"""Peak memory per stage of a long recording: import, sync, map and export (issue 35: <= 2 GB at 30 minutes).

    python benchmarks/bench_memory.py [--minutes 30] [--tactile-hw 240x320] [--camera-hw 480x640] [--workdir DIR]

A short simulated handheld demo (``--seed``, one clip, MuJoCo when installed) is played forwards and
backwards in turn (a triangle wave in time, so every path is continuous) until the recording lasts
``--minutes``, and written as a ROS 2 bag with rosbags' own writer at TacUMI's rates: the right hand's
1-kHz ``WrenchStamped``, both trackers' 60-Hz ``PoseStamped``, both jaws' widths and the lock and
trigger states at 60 Hz, both GelSight ``Image`` streams (rgb8, ``--tactile-hw``) at 16.67 Hz and the
third-person camera as a 30-Hz JPEG ``CompressedImage`` (``--camera-hw``). The images are a smooth
texture that moves from frame to frame (they compress as real ones do, not as noise or as a constant).
The bag is written message by message, so the benchmark itself never holds the recording.

Then each stage runs as its own ``tacumi-transfer`` process, exactly as a user types it:
``import rosbag`` -> ``sync`` -> ``map`` (the demo's true calibration) -> ``export lerobot``, and its
peak resident memory is the kernel's high-water mark of that process image (``VmHWM`` in
``/proc/self/status`` at exit, Linux; ``ru_maxrss`` would also count the benchmark's own pages, forked
before the exec). One JSON object: per stage the peak in MiB, the wall time, the output's size, and the
recording's frame counts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' bag writer and true rig

import numpy as np
from bag_builders import EPOCH_NS, NS, Msgs, ros2_types
from helpers import calibration_files, true_rig

from tacumi_transfer.episode import open_episode, write_episode
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode

REPO = Path(__file__).resolve().parents[1]
RATES_HZ = {"right/ft_wrench": 1000.0, "left/tracker_pose": 60.0, "right/tracker_pose": 60.0,
            "left/gripper_width": 60.0, "right/gripper_width": 60.0, "right/lock_state": 60.0,
            "right/trigger_state": 60.0}
"""The non-image streams, each at its nominal rate."""
TACTILE_HZ, CAMERA_HZ = 1000.0 / 60.0, 30.0
TOPICS = {"right/ft_wrench": ("/bota/wrench", "geometry_msgs/msg/WrenchStamped"),
          "left/tracker_pose": ("/vive/left/pose", "geometry_msgs/msg/PoseStamped"),
          "right/tracker_pose": ("/vive/right/pose", "geometry_msgs/msg/PoseStamped"),
          "left/gripper_width": ("/left/gripper/width", "std_msgs/msg/Float64"),
          "right/gripper_width": ("/right/gripper/width", "std_msgs/msg/Float64"),
          "right/lock_state": ("/right/gripper/lock", "std_msgs/msg/Bool"),
          "right/trigger_state": ("/right/gripper/trigger", "std_msgs/msg/Int8"),
          "left/tactile_image": ("/gelsight/left/image_raw", "sensor_msgs/msg/Image"),
          "right/tactile_image": ("/gelsight/right/image_raw", "sensor_msgs/msg/Image"),
          "scene/camera_rgb": ("/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage")}


def _hw(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    return h, w


def short_demo(folder: Path, seed: int) -> Path:
    """One simulated one-clip handheld demo (no camera), MuJoCo when installed."""
    try:
        import mujoco  # noqa: F401

        engine = "mujoco"
    except ImportError:
        engine = "pybullet"
    layout = sample_board_layout(np.random.default_rng(seed), LayoutRanges(clips=1))
    config = HandheldConfig(render_camera=False, engine=engine)
    return write_episode(folder / "demo.h5", generate_handheld_episode(seed, config, layout))


class Triangle:
    """The demo's streams played forwards and backwards in turn: the value at time ``t`` of the long
    recording is the demo's at ``D - |((t mod 2D) - D)|``, interpolated (poses: components, renormalised)."""

    def __init__(self, demo: Path) -> None:
        with open_episode(demo) as ep:
            self.streams = {k: (np.asarray(ep.stream(k).timestamps[()]), np.asarray(ep.stream(k).data[()], float))
                            for k in RATES_HZ}
        self.t0 = max(t[0] for t, _ in self.streams.values())
        self.D = min(t[-1] for t, _ in self.streams.values()) - self.t0

    def at(self, key: str, t: np.ndarray) -> np.ndarray:
        ts, values = self.streams[key]
        phase = np.mod(t, 2 * self.D)
        local = self.t0 + self.D - np.abs(phase - self.D)
        if key.endswith(("lock_state", "trigger_state")):  # states hold their last value
            idx = np.clip(np.searchsorted(ts, local, side="right") - 1, 0, len(ts) - 1)
            return values[idx]
        out = np.stack([np.interp(local, ts, values[:, j]) for j in range(values.shape[1])], axis=1) \
            if values.ndim == 2 else np.interp(local, ts, values)
        if key.endswith("tracker_pose"):
            out[:, 3:] /= np.linalg.norm(out[:, 3:], axis=1, keepdims=True)
        return out


def texture(hw: tuple[int, int], seed: int) -> np.ndarray:
    """A smooth random RGB texture, twice the frame in each direction, to slide the frames across."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    big = gaussian_filter(rng.normal(size=(2 * hw[0], 2 * hw[1], 3)), sigma=(4, 4, 0))
    big = (big - big.min()) / (np.ptp(big) + 1e-12)
    return (255 * big).astype(np.uint8)


def frame(tex: np.ndarray, hw: tuple[int, int], k: int) -> np.ndarray:
    r, c = (3 * k) % hw[0], (5 * k) % hw[1]
    return np.ascontiguousarray(tex[r:r + hw[0], c:c + hw[1]])


def write_bag(path: Path, tri: Triangle, seconds: float, tactile_hw: tuple[int, int],
              camera_hw: tuple[int, int]) -> dict[str, int]:
    """The long recording as a ROS 2 MCAP bag, written in 1-s blocks in log-time order."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = ros2_types()
    m = Msgs(ts)
    textures = {"left/tactile_image": texture(tactile_hw, 1), "right/tactile_image": texture(tactile_hw, 2),
                "scene/camera_rgb": texture(camera_hw, 3)}
    rates = {**RATES_HZ, "left/tactile_image": TACTILE_HZ, "right/tactile_image": TACTILE_HZ,
             "scene/camera_rgb": CAMERA_HZ}
    counts = {k: int(seconds * r) for k, r in rates.items()}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cons = {k: w.add_connection(topic, mt, typestore=ts) for k, (topic, mt) in TOPICS.items()}
        for second in range(int(np.ceil(seconds))):
            events: list[tuple[int, str, int, np.ndarray]] = []
            for key, rate in rates.items():
                first, last = int(np.ceil(second * rate)), min(counts[key], int(np.ceil((second + 1) * rate)))
                if first >= last:
                    continue
                idx = np.arange(first, last)
                t = idx / rate
                values = tri.at(key, t) if key in RATES_HZ else idx
                for i, ti, v in zip(idx, t, values, strict=True):
                    events.append((EPOCH_NS + int(round(ti * NS)), key, int(i), np.asarray(v)))
            events.sort(key=lambda e: e[0])
            for ns, key, k, v in events:
                mt = TOPICS[key][1]
                if key.endswith("ft_wrench"):
                    msg = m.wrench(ns, v)
                elif key.endswith("tracker_pose"):
                    msg = m.pose(ns, v)
                elif key.endswith("tactile_image"):
                    msg = m.image(ns, frame(textures[key], tactile_hw, k), "rgb8")
                elif key.startswith("scene"):
                    msg = m.compressed(ns, frame(textures[key], camera_hw, k), "jpeg")
                elif mt == "std_msgs/msg/Float64":
                    msg = m.scalar(mt, float(v))
                elif mt == "std_msgs/msg/Bool":
                    msg = m.scalar(mt, bool(v))
                else:
                    msg = m.scalar(mt, int(v))
                w.write(cons[key], ns, ts.serialize_cdr(msg, mt))
    return counts


_MEASURED = """\
import atexit, os, runpy, sys

def _peak():  # the new image's own high-water mark (ru_maxrss would count the parent forked before exec)
    with open("/proc/self/status") as fh:
        kib = next(line.split()[1] for line in fh if line.startswith("VmHWM"))
    with open(os.environ["TACUMI_PEAK_FILE"], "w") as fh:
        fh.write(kib)

atexit.register(_peak)
sys.argv = ["tacumi-transfer", *sys.argv[1:]]
runpy.run_module("tacumi_transfer", run_name="__main__")
"""


def run_stage(args: list[str], cwd: Path) -> dict:
    """One ``tacumi-transfer`` command in its own process: its peak resident memory (``VmHWM``, MiB; all
    threads and the interpreter included) and its wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        peak_file = Path(tmp) / "peak_kib"
        env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg", TACUMI_PEAK_FILE=str(peak_file))
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _MEASURED, *args, "--json"], cwd=cwd, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(args[:2])} failed ({proc.returncode}): {proc.stderr.decode()[-800:]}")
        return {"peak_mib": int(peak_file.read_text()) / 1024.0, "wall_s": wall}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="the recording's length")
    ap.add_argument("--tactile-hw", type=_hw, default=(240, 320))
    ap.add_argument("--camera-hw", type=_hw, default=(480, 640))
    ap.add_argument("--seed", type=int, default=4242)
    ap.add_argument("--workdir", default=None, help="keep the files here (default: a temporary folder)")
    ap.add_argument("--lean-disk", action="store_true",
                    help="delete the bag once imported and the synced file once measured (a 30-minute recording "
                         "at 480x640 needs about 50 GB for the imported file alone)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.workdir or tmp)
        work.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        demo = short_demo(work, args.seed)
        tri = Triangle(demo)
        bag = work / "recording_bag"
        if bag.exists():
            import shutil

            shutil.rmtree(bag)
        counts = write_bag(bag, tri, 60.0 * args.minutes, args.tactile_hw, args.camera_hw)
        built_s = time.perf_counter() - t0
        topic_map = work / "topics.json"
        topic_map.write_text(json.dumps({"streams": {k: {"topic": topic} for k, (topic, _) in TOPICS.items()}}))
        files = calibration_files(true_rig(demo), work)
        cal = [a for flag, path in zip(files[::2], files[1::2], strict=True) if not path.endswith("ft.yaml")
               for a in (flag, path)]  # the mapping reads the tracker and board calibrations
        for name in ("recording.h5", "synced.h5", "mapped.h5"):
            (work / name).unlink(missing_ok=True)
        lerobot = work / "lerobot"
        if lerobot.exists():
            import shutil

            shutil.rmtree(lerobot)
        stages = {
            "import": ["import", "rosbag", str(bag), "--topics", str(topic_map), "--out", "recording.h5"],
            "sync": ["sync", "recording.h5", "--out", "synced.h5"],
            "map": ["map", "recording.h5", *cal, "--out", "mapped.h5"],
            "export": ["export", "lerobot", "recording.h5", "--out", "lerobot"],
        }
        outputs = {"import": "recording.h5", "sync": "synced.h5", "map": "mapped.h5", "export": "lerobot"}
        result: dict = {"minutes": args.minutes, "tactile_hw": list(args.tactile_hw),
                        "camera_hw": list(args.camera_hw), "frames": counts, "build_s": built_s,
                        "bag_mib": _size(bag) / 2**20, "stages": {}}
        for name, stage_args in stages.items():
            stats = run_stage(stage_args, work)
            stats["output_mib"] = _size(work / outputs[name]) / 2**20
            result["stages"][name] = stats
            if args.lean_disk and name == "import":
                import shutil

                shutil.rmtree(bag)
            elif args.lean_disk and name == "sync":
                (work / "synced.h5").unlink()
            print(f"{name}: {stats['peak_mib']:.0f} MiB peak, {stats['wall_s']:.1f} s", file=sys.stderr)
        result["peak_mib"] = max(s["peak_mib"] for s in result["stages"].values())
    print(json.dumps(result, indent=2))
    return result


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


if __name__ == "__main__":
    main()
