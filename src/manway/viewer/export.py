"""A replay as one self-contained file: a static HTML page (viser's client with the recording
embedded: any browser plays it, offline) or a ``.viser`` recording (viser's own player), and
what such a file holds, read back."""

from __future__ import annotations

import base64
import contextlib
import io
import re
import socket
from dataclasses import dataclass
from pathlib import Path

import msgspec
import viser
import zstandard

from manway.errors import ConfigError
from manway.sim.run_log import Replay
from manway.viewer.scene import ReplayScene

__all__ = ["EXPORT_SUFFIXES", "ExportSummary", "export_replay", "read_export"]

#: The file kinds an export can write, by suffix.
EXPORT_SUFFIXES = (".html", ".viser")
_EMBED = re.compile(r'window\.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]*)"')


@dataclass(frozen=True)
class ExportSummary:
    """What a recording holds: ``frames`` distinct instants, spanning ``duration_s`` s."""

    frames: int
    duration_s: float


def _free_port() -> int:
    """A loopback port free now: the export's server is never visited, only recorded."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def export_replay(replay: Replay, path: Path | str) -> ExportSummary:
    """Record every frame of ``replay`` at its own times into ``path`` (.html or .viser) and
    return what the written file holds (read back from it).

    Raises:
        ConfigError: another suffix, or a path that cannot be written.
    """
    path = Path(path)
    if path.suffix not in EXPORT_SUFFIXES:
        raise ConfigError(f"--export {path}: the file must end in {' or '.join(EXPORT_SUFFIXES)}")
    # viser prints its banner whatever verbose says; an export's server is never visited.
    with contextlib.redirect_stdout(io.StringIO()):
        content = _record(replay, path.suffix)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, str):
            path.write_text(content)
        else:
            path.write_bytes(content)
    except OSError as exc:
        raise ConfigError(f"--export {path}: cannot write it ({exc.strerror})") from None
    return read_export(path)


def _record(replay: Replay, suffix: str) -> bytes | str:
    """Every frame of the replay through a scene on a server nobody visits, recorded."""
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        scene = ReplayScene(server, replay)
        scene.look_at_robot()
        recording = server.get_scene_serializer()
        t = replay.t_s
        for k in range(1, replay.n_frames):
            recording.insert_sleep(float(t[k] - t[k - 1]))
            scene.show(k)
        return recording.as_html() if suffix == ".html" else recording.serialize()
    finally:
        server.stop()


def read_export(path: Path | str) -> ExportSummary:
    """Decode an exported file (.html or .viser): its number of distinct frame instants and
    its duration.

    Raises:
        ConfigError: the file is missing or holds no recording.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read it ({exc.strerror})") from None
    if path.suffix == ".html":
        match = _EMBED.search(raw.decode("utf-8", errors="replace"))
        if match is None:
            raise ConfigError(f"{path} holds no embedded recording")
        raw = base64.b64decode(match.group(1))
    try:
        # [8 bytes: inner size] zstd([8 bytes: msgpack length] msgpack, binary buffers).
        size = int.from_bytes(raw[:8], "little")
        inner = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=size)
        length = int.from_bytes(inner[:8], "little")
        payload = msgspec.msgpack.decode(inner[8 : 8 + length])
        instants = {float(t) for t, _ in payload["messages"]}
        return ExportSummary(len(instants), float(payload["durationSeconds"]))
    except (zstandard.ZstdError, msgspec.DecodeError, KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{path} is not a viser recording ({exc})") from None
