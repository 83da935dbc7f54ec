"""``manway view``: a run's replay in the browser (viser), live or exported to one file.

See docs/viewer.md for the replay file, the overlays and why viser.
"""

from manway.viewer.export import ExportSummary, export_replay, read_export
from manway.viewer.paths import open_replay, run_directory
from manway.viewer.scene import LAYERS, ReplayScene
from manway.viewer.server import ReplayViewer

__all__ = [
    "LAYERS",
    "ExportSummary",
    "ReplayScene",
    "ReplayViewer",
    "export_replay",
    "open_replay",
    "read_export",
    "run_directory",
]
