"""A meshcat server bound to the loopback interface only, and its life cycle.

meshcat's own server binds its web server to every interface (tornado's default
address). Here the same bridge (``meshcat.servers.zmqserver.ZMQWebSocketBridge``) runs in
a child process whose web app listens on ``127.0.0.1`` (its ZeroMQ socket already does).
:func:`loopback_server` starts it and always ends it: on return, on an exception, on
Ctrl-C, and on SIGTERM/SIGHUP, which are turned into a clean exit for the duration.

Run as a module it is the server itself: ``python -m tacumi_transfer.viewer.server``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Iterator

LOOPBACK = "127.0.0.1"


class _Terminated(Exception):
    """SIGTERM or SIGHUP arrived."""


@contextlib.contextmanager
def exit_on_signals() -> Iterator[None]:
    """Within the block, SIGTERM and SIGHUP raise :class:`_Terminated` (so ``finally`` clauses run)."""
    def handler(signum, frame):
        raise _Terminated(signal.Signals(signum).name)

    previous = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        try:
            previous[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):  # not the main thread: leave the defaults
            pass
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextlib.contextmanager
def loopback_server() -> Iterator[tuple[str, str]]:
    """Start the server; yield ``(zmq_url, web_url)``; always stop it."""
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-u", "-m", "tacumi_transfer.viewer.server"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, env=env)
    try:
        urls: dict[str, str] = {}
        assert proc.stdout is not None  # stdout=PIPE
        while len(urls) < 2:
            line = proc.stdout.readline().decode(errors="replace").strip()
            if not line and proc.poll() is not None:
                raise RuntimeError(f"the meshcat server exited with status {proc.returncode}")
            key, _, value = line.partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
        yield urls["zmq_url"], urls["web_url"]
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main() -> None:  # the child process
    import tornado.web
    from meshcat.servers import zmqserver

    class LoopbackApplication(tornado.web.Application):
        def listen(self, port, address=LOOPBACK, **kwargs):
            return super().listen(port, address=LOOPBACK, **kwargs)

    class LoopbackBridge(zmqserver.ZMQWebSocketBridge):
        def make_app(self):
            return LoopbackApplication([
                (r"/static/(.*)", zmqserver.StaticFileHandlerNoCache,
                 {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML}),
                (r"/", zmqserver.WebSocketHandler, {"bridge": self})])

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    bridge = LoopbackBridge(host=LOOPBACK)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}")
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
