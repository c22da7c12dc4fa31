"""Loop-thread CPU per tab frame with N playing tabs: viewer.server.fastpose against viser's
setters.

Run: ``.venv/bin/python benchmarks/bench_tick.py [--clients 30] [--seconds 10]``. An
in-process :class:`viewer.app.ViewerApp` and ``--clients`` raw websocket clients
(tests/raw_viser_client.py), all playing the default scenario. Figures are CPU time of the
threads themselves (``time.thread_time``), so a busy shared machine changes them much less
than wall-clock rates (it still changes the pose rates printed beside them).

Two phases in the same process: (1) the app as shipped (per-frame writes through
:mod:`viewer.server.fastpose`), (2) the baseline, the same tabs with those writes sent through
viser's public setters (``fastpose`` patched to call them). Printed per phase: the loop
thread's CPU per tab frame and its split (pose writes, readouts, plot refresh), the CPU share
of every thread of the process, the pose rate the clients receive; and the ratio fast /
baseline of the loop's CPU per frame.
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from _common import print_load  # noqa: E402  (this folder: the load line)
from attitude_lab.viewer.app import ViewerApp  # noqa: E402
from attitude_lab.viewer.panels import plots as plots_mod  # noqa: E402
from attitude_lab.viewer.panels import readouts as readouts_mod  # noqa: E402
from attitude_lab.viewer.scene import views as scene_mod  # noqa: E402
from attitude_lab.viewer.server import fastpose  # noqa: E402
from attitude_lab.viewer.tab import playback as playback_mod  # noqa: E402
from attitude_lab.viewer.tab import session as session_mod  # noqa: E402
from raw_viser_client import RawClient  # noqa: E402


def thread_cpu() -> dict[int, tuple[float, str]]:
    """CPU seconds of each thread of this process, with its Python thread name."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[int(tid)] = ((int(fields[11]) + int(fields[12])) / tick, names.get(int(tid), "?"))
    return out


class Meter:
    """Accumulates ``time.thread_time`` spent in wrapped methods."""

    def __init__(self) -> None:
        self.cpu: collections.defaultdict[str, float] = collections.defaultdict(float)
        self.calls: collections.Counter[str] = collections.Counter()

    def wrap(self, cls: Any, name: str, key: str) -> None:
        original = getattr(cls, name)

        def timed(obj: Any, *args: Any, **kwargs: Any) -> Any:
            t0 = time.thread_time()
            try:
                return original(obj, *args, **kwargs)
            finally:
                self.cpu[key] += time.thread_time() - t0
                self.calls[key] += 1

        setattr(cls, name, timed)


def public_setters() -> dict[str, Any]:
    """``fastpose`` functions replaced by viser's public setters (the baseline); the originals."""
    saved = {k: getattr(fastpose, k) for k in ("set_wxyz", "set_position", "set_prop")}
    fastpose_targets = (scene_mod, plots_mod)  # the modules that import fastpose's setters

    def set_wxyz(h: Any, v: Any) -> None:
        h.wxyz = tuple(v)

    def set_position(h: Any, v: Any) -> None:
        h.position = tuple(v)

    def set_prop(h: Any, name: str, v: Any) -> None:
        setattr(h, name, v)

    for mod in fastpose_targets:
        for k, f in (
            ("set_wxyz", set_wxyz),
            ("set_position", set_position),
            ("set_prop", set_prop),
        ):
            if hasattr(mod, k):
                setattr(mod, k, f)
    return saved


def restore(saved: dict[str, Any]) -> None:
    for mod in (scene_mod, plots_mod):
        for k, f in saved.items():
            if hasattr(mod, k):
                setattr(mod, k, f)


async def phase(app: ViewerApp, clients: list[RawClient], meter: Meter, seconds: float) -> dict:
    await asyncio.sleep(1.0)
    meter.cpu.clear()
    meter.calls.clear()
    for c in clients:
        c.pose_times.clear()
    before = thread_cpu()
    t0 = time.perf_counter()
    await asyncio.sleep(seconds)
    dt = time.perf_counter() - t0
    after = thread_cpu()
    shares: dict[str, float] = collections.defaultdict(float)
    for tid, (cpu, name) in after.items():
        shares[name.split("-")[0] if name.startswith("Thread") else name] += (
            cpu - before.get(tid, (0.0, name))[0]
        ) / dt
    rates = sorted(len(c.pose_times) / dt for c in clients)
    return {
        "dt": dt,
        "frames": meter.calls["show_time"],
        "cpu": dict(meter.cpu),
        "shares": dict(shares),
        "rate_min": rates[0],
        "rate_median": rates[len(rates) // 2],
    }


def report(title: str, r: dict) -> float:
    frames = max(r["frames"], 1)
    per = r["cpu"].get("tick", 0.0) / frames * 1e6
    print(
        f"{title}: {r['frames']} tab frames in {r['dt']:.0f} s; loop CPU {per:.0f} us per tab "
        f"frame (pose writes {r['cpu'].get('show_state', 0.0) / frames * 1e6:.0f}, readouts "
        f"{r['cpu'].get('readouts', 0.0) / frames * 1e6:.0f}, plots "
        f"{r['cpu'].get('plots', 0.0) / frames * 1e6:.0f}); poses/s per client min "
        f"{r['rate_min']:.1f}, median {r['rate_median']:.1f}"
    )
    top = sorted(r["shares"].items(), key=lambda kv: -kv[1])[:4]
    print("   CPU by thread: " + ", ".join(f"{k} {v * 100:.0f} %" for k, v in top))
    return per


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=30)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    print_load()
    meter = Meter()
    meter.wrap(session_mod.Session, "tick", "tick")
    meter.wrap(playback_mod.TabPlayback, "show_time", "show_time")
    meter.wrap(playback_mod.TabPlayback, "push_plots", "plots")
    meter.wrap(scene_mod.SceneHandles, "show_state", "show_state")
    meter.wrap(readouts_mod.ReadoutController, "show_time", "readouts")
    app = ViewerApp(port=0)
    app.start()

    async def run() -> tuple[dict, dict]:
        clients = [await RawClient(app.url).connect() for _ in range(args.clients)]
        for c in clients:
            await c.wait_ready(timeout=120.0)
        fast = await phase(app, clients, meter, args.seconds)
        saved = public_setters()
        try:
            base = await phase(app, clients, meter, args.seconds)
        finally:
            restore(saved)
        for c in clients:
            await c.close()
        return fast, base

    try:
        fast, base = asyncio.run(run())
    finally:
        app.stop()
    print(f"{args.clients} playing tabs (raw clients in this process)")
    a = report("fastpose writes (shipped)", fast)
    b = report("viser public setters (baseline)", base)
    print(f"loop CPU per tab frame, fast / baseline: {a / b:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
