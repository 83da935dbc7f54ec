"""The live viewer: a viser server showing one replay, with a timeline (scrub, play, pause, any
speed), the layers' switches and the frame's caption in its control panel."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import viser

from manway.sim.run_log import Replay
from manway.viewer.scene import LAYERS, ReplayScene

__all__ = ["ReplayViewer"]

#: Playback updates per second of wall time.
_PLAY_HZ = 30.0


class ReplayViewer:
    """Serves ``replay`` on ``port`` (viser takes the next free one if it is taken: see
    :attr:`port`) until :meth:`stop`. ``title`` heads the control panel."""

    def __init__(self, replay: Replay, port: int = 8080, title: str = "") -> None:
        self.replay = replay
        self.server = viser.ViserServer(port=port, verbose=False)
        self.scene = ReplayScene(self.server, replay)
        self.scene.look_at_robot()
        t = replay.t_s
        gui = self.server.gui
        meta = replay.meta
        heading = meta["experiment"] or "run"
        gui.add_markdown(
            f"**{heading}** {title}  \n{replay.n_frames} frames at {meta['rate_hz']:g} Hz, "
            f"{t[0]:.2f} to {t[-1]:.2f} s"
            + (
                f"  \n{meta['dropped_frames']} frames past the log's budget"
                if meta["dropped_frames"]
                else ""
            )
        )
        step = 1.0 / float(meta["rate_hz"])
        self.time = gui.add_slider(
            "time (s)",
            # Rounded to the microsecond: the clock's sums of 1 ms carry float noise.
            min=round(float(t[0]), 6),
            max=round(float(max(t[-1], t[0] + step)), 6),
            step=step,
            initial_value=round(float(t[0]), 6),
        )
        self.play = gui.add_button("play / pause")
        self.speed = gui.add_number("speed (x)", 1.0, min=0.01, max=100.0, step=0.01)
        self.caption = gui.add_markdown(self._caption(0))
        with gui.add_folder("layers"):
            self.switches = {name: gui.add_checkbox(name, True) for name in LAYERS}
        for name, box in self.switches.items():
            box.on_update(self._layer_switch(name, box))
        self.time.on_update(lambda _: self._show_time(self.time.value))
        self.play.on_click(lambda _: self._toggle())
        self._playing = threading.Event()
        self._stopped = threading.Event()
        self._lock = threading.Lock()
        self._player = threading.Thread(target=self._run_player, daemon=True)
        self._player.start()

    def _layer_switch(
        self, name: str, box: viser.GuiCheckboxHandle
    ) -> Callable[[viser.GuiEvent], None]:
        return lambda _: self.scene.set_layer(name, box.value)

    @property
    def port(self) -> int:
        return self.server.get_port()

    def _caption(self, k: int) -> str:
        return f"`{self.scene.captions[k]}`"

    def _show_time(self, t: float) -> None:
        k = int(
            np.clip(np.searchsorted(self.replay.t_s, t + 1e-9) - 1, 0, self.replay.n_frames - 1)
        )
        with self._lock:
            if k != self.scene.frame:
                self.scene.show(k)
                self.caption.content = self._caption(k)

    def _toggle(self) -> None:
        if self._playing.is_set():
            self._playing.clear()
            return
        if self.time.value >= self.time.max:
            self._seek(self.time.min)
        self._playing.set()

    def _run_player(self) -> None:
        """Advance the timeline at ``speed`` times real time while playing; stop at the end."""
        last = time.perf_counter()
        while not self._stopped.wait(1.0 / _PLAY_HZ):
            now = time.perf_counter()
            if self._playing.is_set():
                t = min(self.time.value + (now - last) * float(self.speed.value), self.time.max)
                self._seek(t)
                if t >= self.time.max:
                    self._playing.clear()
            last = now

    def _seek(self, t: float) -> None:
        """Move the timeline to t (its callback shows the frame, in every client)."""
        # viser's handles declare ``value`` through a generic property mypy reads as read-only.
        self.time.value = t  # type: ignore[misc]

    def stop(self) -> None:
        """Stop the player and the server."""
        self._stopped.set()
        self._player.join()
        self.server.stop()
