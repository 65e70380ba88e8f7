"""The self-contained HTML page: meshcat's viewer JavaScript, the scene's commands (msgpack,
base64 data URLs, exactly as meshcat's ``static_html`` embeds them) and a small overlay naming
the result, the deflection magnification factor and the time. No network access is needed.

This module builds the page's text only (the scene uses it; :mod:`micromacro.viz.export` writes
it to a file)."""

from __future__ import annotations

import html as _html
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

from .backend import umsgpack, zmqserver
from .theme import COLORS

if TYPE_CHECKING:
    from .scene import ViewerScene

_TEMPLATE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  body {{ margin: 0; }}
  #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
  #micromacro-overlay {{
    position: absolute; left: 12px; top: 10px; padding: 8px 12px; border-radius: 6px;
    background: rgba(255, 255, 255, 0.82); color: #1a1a1a; pointer-events: none;
    font: 14px/1.45 -apple-system, "Segoe UI", Helvetica, Arial, sans-serif;
  }}
  #micromacro-overlay b {{ font-size: 15px; }}
  .mm-key {{ display: inline-block; width: 18px; height: 4px; margin: 0 6px 3px 0; vertical-align: middle; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{overlay}
<script>
{mainjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
{commands}
{extra}
</script>
</body>
</html>
"""

_OVERLAY = """<div id="micromacro-overlay">
<b>{name}</b> &middot; <span id="mm-factor">{factor}</span><br>
t = <span id="mm-time">{t0:.2f}</span> s of {t1:.2f} s<br>
<span class="mm-key" style="background:#{desired:06x};opacity:.6"></span>desired path<br>
<span class="mm-key" style="background:#{ee:06x}"></span>end-effector trail<br>
<span class="mm-key" style="background:#{tip:06x}"></span>macro-tip trail{tip_note}<br>
{reference}<span style="font-size:12px;color:#555">play, pause, time, speed (timeScale): Animations, top right</span>
</div>"""

# keep the overlay's clock in step with meshcat's animator; open the controls on the animation
_EXTRA = """(function () {{
  var t0 = {t0!r}, el = document.getElementById("mm-time");
  function tick() {{
    if (viewer.animator) el.textContent = (t0 + viewer.animator.time * {speed!r}).toFixed(2);
    requestAnimationFrame(tick);
  }}
  tick();
  viewer.gui.open();
  if (viewer.gui.__folders && viewer.gui.__folders["Scene"]) viewer.gui.__folders["Scene"].close();
}})();"""


def _viewer_js() -> str:
    with open(os.path.join(zmqserver.VIEWER_ROOT, "main.min.js"), encoding="utf-8") as f:
        return f.read()


class Command(Protocol):
    """A meshcat command (``meshcat.commands.SetObject``, ``SetTransform``, ``SetAnimation``, ...)."""

    def lower(self) -> object:
        """The command as the plain data meshcat packs with msgpack."""
        ...


def page(commands: Sequence[Command], scene: ViewerScene | None = None) -> str:
    """The HTML text: the viewer, then every command in order (the last one starts the
    animation), and, for a scene, the overlay."""
    create_command = zmqserver.create_command
    body = "".join(create_command(umsgpack.packb(c.lower())) for c in commands)
    if scene is None:
        return _TEMPLATE.format(title="MeshCat", overlay="", mainjs=_viewer_js(), commands=body, extra="")
    magnified = scene.magnify != 1.0
    overlay = _OVERLAY.format(
        name=_html.escape(scene.name),
        factor=_html.escape(scene.label) + (" (robot and macro-tip trail; paths true scale)" if magnified else ""),
        t0=scene.t0,
        t1=float(scene.frames.times[-1]),
        desired=COLORS["desired"],
        ee=COLORS["end_effector"],
        tip=COLORS["macro_tip"],
        tip_note=" (magnified)" if magnified else "",
        reference=(
            f'<span class="mm-key" style="background:#{COLORS["reference"]:06x};opacity:.5"></span>'
            "rigid reference (ghost)<br>"
            if scene.has_reference
            else ""
        ),
    )
    speed = scene.fps / scene.frames.fps
    extra = _EXTRA.format(t0=scene.t0, speed=speed)
    title = f"{scene.name} - micromacro viewer ({scene.label})"
    return _TEMPLATE.format(title=_html.escape(title), overlay=overlay, mainjs=_viewer_js(), commands=body, extra=extra)
