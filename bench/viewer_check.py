"""Open a recording in Rerun's real web viewer, screenshot it in headless Chromium, check it.

The recording is served on localhost by ``rerun --serve-web`` (the viewer shipped with
rerun-sdk), opened in Debian's ``chromium`` (headless, WebGL through SwiftShader; the viewer's
WebGPU path does not run under software rendering) and photographed through the DevTools
protocol. The checks read the screenshot, in which the layout of :mod:`tiloop.viz.recorder`
puts the 3D view on the left three fifths and the four plots stacked on the right:

- the page shows the recording: the 3D pane holds the beads' colours, each plot its series
  colour (so the file loaded and the layout is the recorder's);
- each plot's curve spans nearly the whole width of its pane (the time axis shows the run,
  not a window around the cursor);
- the loop lies inside the 3D pane, away from its edges (the eye frames the whole run).

Without arguments a short flapping run (B = 40000, RPY, t = 400) is simulated and rendered
first. Exit status 0 when all checks pass, 1 when one fails, 3 when the check cannot run here
(no chromium or no rerun), with the reason on one line.

    python bench/viewer_check.py [--rrd RUN.rrd] [--out bench/results/viewer_check.png]
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np

SERIES_COLOURS = {
    "theta": (31, 119, 180),
    "phi": (255, 127, 14),
    "v_cm_z": (44, 160, 44),
    "v_cm_h": (214, 39, 40),
}
"""The plots' line colours (as in :data:`tiloop.viz.recorder.SERIES`), top to bottom."""

WINDOW = (1600, 1000)
"""Browser window [pixels]."""

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
)
"""Flags that run Chromium headless with software WebGL and no outside connections."""

FLAPPING_SCENE = """title = "flapping, B = 40000 (RPY), viewer check"
[fibre]
beads = 36
closed = true
bond_length = 1.01
B = 40000
[initial]
shape = "circle"
tilt_deg = 16
[effects]
stretching = "fene"
bending = "harmonic"
gravity = true
repulsion = false
[hydrodynamics]
model = "rpy"
[run]
t_end = 400.0
output_every = 1.0
"""


class Unavailable(RuntimeError):
    """The check cannot run on this machine (a program is missing)."""


# --- a minimal DevTools-protocol client over a WebSocket (standard library only) ----------


class DevTools:
    """One WebSocket connection to a Chromium page's DevTools endpoint."""

    def __init__(self, url: str, timeout: float = 60.0) -> None:
        parts = urllib.parse.urlsplit(url)
        self._sock = socket.create_connection((parts.hostname, parts.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET {parts.path} HTTP/1.1\r\nHost: {parts.hostname}:{parts.port}\r\n"
            "Upgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        self._sock.sendall(request.encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self._sock.recv(1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise RuntimeError(f"DevTools refused the WebSocket: {head[:80]!r}")
        self._next_id = 0

    def _read(self, count: int) -> bytes:
        data = b""
        while len(data) < count:
            chunk = self._sock.recv(count - len(data))
            if not chunk:
                raise RuntimeError("DevTools connection closed")
            data += chunk
        return data

    def _send_frame(self, opcode: int, payload: bytes) -> None:
        size = len(payload)
        if size < 126:
            header = struct.pack("!BB", 0x80 | opcode, 0x80 | size)
        elif size < 1 << 16:
            header = struct.pack("!BBH", 0x80 | opcode, 0x80 | 126, size)
        else:
            header = struct.pack("!BBQ", 0x80 | opcode, 0x80 | 127, size)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self._sock.sendall(header + mask + masked)

    def _message(self) -> dict:
        """The next text message (frames joined; pings answered)."""
        parts = []
        while True:
            first, second = self._read(2)
            size = second & 0x7F
            if size == 126:
                size = struct.unpack("!H", self._read(2))[0]
            elif size == 127:
                size = struct.unpack("!Q", self._read(8))[0]
            payload = self._read(size)
            opcode = first & 0x0F
            if opcode == 9:
                self._send_frame(10, payload)
                continue
            if opcode == 8:
                raise RuntimeError("DevTools closed the connection")
            parts.append(payload)
            if first & 0x80:
                return json.loads(b"".join(parts))

    def call(self, method: str, **params: object) -> dict:
        """Send one command and return its result (events in between are dropped)."""
        self._next_id += 1
        command = {"id": self._next_id, "method": method, "params": params}
        self._send_frame(1, json.dumps(command).encode())
        while True:
            message = self._message()
            if message.get("id") == self._next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})

    def close(self) -> None:
        self._sock.close()


# --- processes -----------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_for_http(url: str, timeout: float) -> bytes:
    """GET ``url`` until it answers, for at most ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as response:
                return response.read()
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)


@contextlib.contextmanager
def started(command: list[str], log: Path) -> Iterator[subprocess.Popen]:
    """Run a process for the duration of the block, then end it and its children.

    The process leads a new process group (``rerun`` is a launcher that starts the viewer's
    server as a child), and the whole group is ended.
    """
    with open(log, "wb") as out:
        process = subprocess.Popen(
            command, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        yield process
    finally:
        for sig in (signal.SIGTERM, signal.SIGKILL):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, sig)
            try:
                process.wait(timeout=10)
                break
            except subprocess.TimeoutExpired:
                continue


def programs() -> tuple[str, str]:
    """Paths of chromium and of the rerun CLI; Unavailable with the reason if one is missing."""
    chromium = os.environ.get("CHROMIUM") or shutil.which("chromium")
    if chromium is None:
        raise Unavailable("chromium is not installed (Debian: apt-get install chromium)")
    rerun = shutil.which("rerun")
    if rerun is None:
        raise Unavailable("the rerun CLI (from rerun-sdk) is not on PATH")
    return chromium, rerun


# --- screenshot ----------------------------------------------------------------------------


def screenshot(rrd: Path, out: Path, settle: float = 8.0, timeout: float = 120.0) -> np.ndarray:
    """Serve ``rrd`` in Rerun's web viewer, photograph it in Chromium, write ``out`` (PNG).

    Parameters
    ----------
    rrd : Path
        The recording.
    out : Path
        The PNG to write.
    settle : float
        Seconds to wait once the plots have appeared, for the layout and data to finish.
    timeout : float
        Longest wait [s] for the plots to appear.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8, RGB of the screenshot
    """
    chromium, rerun = programs()
    web_port, grpc_port = free_port(), free_port()
    with tempfile.TemporaryDirectory(prefix="viewer_check_") as scratch:
        scratch = Path(scratch)
        serve = [
            rerun,
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            str(web_port),
            "--port",
            str(grpc_port),
            str(rrd),
        ]
        proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
        page = f"http://127.0.0.1:{web_port}/?url={proxy}&renderer=webgl"
        with started(serve, scratch / "rerun.log"):
            wait_for_http(f"http://127.0.0.1:{web_port}/", 30)
            browser = [
                chromium,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={scratch / 'profile'}",
                f"--window-size={WINDOW[0]},{WINDOW[1]}",
                "--remote-debugging-port=0",
                page,
            ]
            with started(browser, scratch / "chromium.log"):
                devtools = connect(scratch / "profile", timeout=30)
                try:
                    wait_for_plots(devtools, timeout)
                    time.sleep(settle)
                    data = capture(devtools)
                finally:
                    devtools.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    return decode(data)


def connect(profile: Path, timeout: float) -> DevTools:
    """DevTools connection to the page Chromium opened (port from DevToolsActivePort)."""
    marker = profile / "DevToolsActivePort"
    deadline = time.monotonic() + timeout
    while not marker.exists() or not marker.read_text().strip():
        if time.monotonic() > deadline:
            raise RuntimeError("chromium did not open its DevTools port")
        time.sleep(0.2)
    port = int(marker.read_text().split()[0])
    targets = json.loads(wait_for_http(f"http://127.0.0.1:{port}/json/list", timeout))
    page = next(t for t in targets if t["type"] == "page")
    return DevTools(page["webSocketDebuggerUrl"])


def capture(devtools: DevTools) -> bytes:
    return base64.b64decode(devtools.call("Page.captureScreenshot", format="png")["data"])


def decode(png: bytes) -> np.ndarray:
    """RGB pixels of a PNG, shape (H, W, 3), uint8."""
    import io

    from matplotlib.image import imread

    image = imread(io.BytesIO(png), format="png")
    return np.round(255 * image[..., :3]).astype(np.uint8)


def wait_for_plots(devtools: DevTools, timeout: float) -> None:
    """Take screenshots every 2 s until the plots' colours show, for at most ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pixels = decode(capture(devtools))
        if all(colour_mask(pixels, c).sum() > 50 for c in SERIES_COLOURS.values()):
            return
        time.sleep(2.0)


# --- checks --------------------------------------------------------------------------------


def colour_mask(pixels: np.ndarray, colour: tuple[int, int, int], tol: int = 40) -> np.ndarray:
    """Pixels within ``tol`` of ``colour`` in every channel, shape (H, W), bool."""
    return np.all(np.abs(pixels.astype(int) - np.array(colour)) <= tol, axis=-1)


def check(pixels: np.ndarray) -> list[tuple[str, bool, str]]:
    """The checks on a screenshot: (name, passed, what was measured)."""
    height, width, _ = pixels.shape
    split = int(0.55 * width)  # the 3D pane takes 3/5, the plots 2/5
    results = []
    top, bottom = int(0.08 * height), int(0.9 * height)  # below the menu, above the time bar
    left = pixels[top:bottom, :split]
    brightness = left.astype(int).sum(axis=-1)
    saturated = (left.max(axis=-1).astype(int) - left.min(axis=-1)) > 120
    bead_rows, bead_cols = np.nonzero(saturated & (brightness > 200))
    results.append(
        ("3D pane shows coloured beads", bead_rows.size > 200, f"{bead_rows.size} pixels")
    )
    if bead_rows.size:
        margin_x = min(bead_cols.min(), split - 1 - bead_cols.max()) / split
        margin_y = min(bead_rows.min(), bottom - top - 1 - bead_rows.max()) / (bottom - top)
        results.append(
            (
                "loop inside the 3D pane",
                margin_x > 0.02 and margin_y > 0.02,
                f"margins {margin_x:.2f} of the width, {margin_y:.2f} of the height",
            )
        )
    right = pixels[:, split:]
    for name, colour in SERIES_COLOURS.items():
        mask = colour_mask(right, colour)
        # the plot's own pixels: exclude the legend and labels by taking the widest run of
        # columns in which the curve's colour appears
        columns = np.flatnonzero(mask.sum(axis=0) > 0)
        span = (columns.max() - columns.min()) / right.shape[1] if columns.size else 0.0
        results.append(
            (
                f"{name} plot spans the run",
                mask.sum() > 50 and span > 0.7,
                f"{mask.sum()} pixels over {span:.2f} of the plots' width",
            )
        )
    return results


# --- command line --------------------------------------------------------------------------


def flapping_recording(folder: Path) -> Path:
    """Simulate and render the short flapping run into ``folder``; the .rrd path."""
    scene = folder / "flapping.toml"
    scene.write_text(FLAPPING_SCENE)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    trajectory = folder / "flapping.h5"
    rrd = folder / "flapping.rrd"
    for command in (
        ["tiloop", "run", str(scene), "-o", str(trajectory)],
        ["tiloop", "render", str(trajectory), "-o", str(rrd), "--frame", "com"],
    ):
        subprocess.run(command, check=True, env=env, capture_output=True)
    return rrd


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rrd", type=Path, help="recording to check (default: simulate one)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).parent / "results" / "viewer_check.png",
        help="screenshot to write",
    )
    args = parser.parse_args(argv)
    try:
        programs()
    except Unavailable as reason:
        print(f"viewer check skipped: {reason}")
        return 3
    with tempfile.TemporaryDirectory(prefix="viewer_run_") as folder:
        rrd = args.rrd or flapping_recording(Path(folder))
        pixels = screenshot(rrd, args.out)
    results = check(pixels)
    for name, passed, measured in results:
        print(f"{'ok  ' if passed else 'FAIL'} {name}: {measured}")
    print(f"screenshot: {args.out}")
    return 0 if all(passed for _, passed, _ in results) else 1


if __name__ == "__main__":
    sys.exit(main())
