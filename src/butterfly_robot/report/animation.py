"""Animation of a run: data for the HTML player, and GIF/MP4/HTML files.

A frame shows the figure-eight frame rotated by ``theta``, the ball at its world
position ``Pi(theta) rho`` with a marker turned by its spin angle
``int omega_b dt`` (so rolling is visible), and the trace of the ball centre.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot.io import atomic_write, atomic_write_text
from butterfly_robot.model.robot import Robot
from butterfly_robot.simulation.results import SimulationResult

__all__ = ["PLAYER_JS", "animation_data", "player_html", "write_animation"]

FloatArray = NDArray[np.float64]

#: Frames per second of the player and of the files.
FPS = 25


def animation_data(
    robot: Robot, run: SimulationResult, label: str, fps: int = FPS, t_max: float | None = None
) -> dict[str, Any]:
    """JSON-ready frames of ``run``: time, frame angle, ball world position and spin angle.

    ``t_max`` (s) ends the animation early (a long run would make a large page)."""
    t_end = float(run.t[-1]) if t_max is None else min(float(run.t[-1]), t_max)
    t_frames = np.arange(0.0, t_end + 1e-12, 1.0 / fps)
    # Only the samples the frames need (and the one after): the rest of a long run
    # would cost a root search per sample for nothing.
    n = min(len(run.t), int(np.searchsorted(run.t, t_end, side="right")) + 1)
    t, states = run.t[:n], run.states[:n]
    d = robot.dynamics
    xi = d.to_internal(states)
    rho = robot.geometry.ball_centre(xi[:, 1])
    c, s = np.cos(xi[:, 0]), np.sin(xi[:, 0])
    bx = c * rho[:, 0] - s * rho[:, 1]
    by = s * rho[:, 0] + c * rho[:, 1]
    spin = d.ball_spin(states)
    spin_angle = np.concatenate([[0.0], np.cumsum(0.5 * (spin[1:] + spin[:-1]) * np.diff(t))])
    contour = robot.geometry.contour(np.linspace(0, 2 * np.pi, 181))

    def at(y: FloatArray) -> list[float]:
        return [round(float(v), 6) for v in np.interp(t_frames, t, y)]

    return {
        "label": label,
        "status": run.status,
        # The verdict says more than the status (a completed run may not hold the orbit).
        "verdict": (run.metadata.get("verdict") or {}).get("verdict"),
        "message": run.message,
        "t": [round(float(v), 4) for v in t_frames],
        "theta": at(states[:, 0]),
        "x": at(bx),
        "y": at(by),
        "spin": at(spin_angle),
        "contour": [[round(float(p[0]), 6), round(float(p[1]), 6)] for p in contour],
        "ball_radius": robot.params.ball.radius,
        "rolling_radius": robot.params.rolling_radius,
    }


PLAYER_JS = r"""
(function () {
  const runs = JSON.parse(document.getElementById('anim-data').textContent);
  const canvas = document.getElementById('robot');
  const ctx = canvas.getContext('2d');
  const play = document.getElementById('play');
  const slider = document.getElementById('slider');
  const tlabel = document.getElementById('time');
  const select = document.getElementById('run');
  runs.forEach((r, i) => { const o = document.createElement('option'); o.value = i; o.textContent = r.label + ' (' + (r.verdict || r.status) + ')'; select.appendChild(o); });
  let run = runs[0], k = 0, playing = false, last = null;
  function scale() { let m = 0; run.contour.forEach(p => { m = Math.max(m, Math.hypot(p[0], p[1])); }); return 0.42 * Math.min(canvas.width, canvas.height) / (m + 2 * run.ball_radius); }
  function draw() {
    const s = scale(), cx = canvas.width / 2, cy = canvas.height / 2;
    const th = run.theta[k], c = Math.cos(th), sn = Math.sin(th);
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    ctx.lineWidth = 6; ctx.strokeStyle = '#445'; ctx.beginPath();
    run.contour.forEach((p, i) => { const x = c * p[0] - sn * p[1], y = sn * p[0] + c * p[1]; const X = cx + s * x, Y = cy - s * y; if (i === 0) ctx.moveTo(X, Y); else ctx.lineTo(X, Y); });
    ctx.closePath(); ctx.stroke();
    ctx.fillStyle = '#445'; ctx.beginPath(); ctx.arc(cx, cy, 5, 0, 2 * Math.PI); ctx.fill();
    ctx.lineWidth = 1.5; ctx.strokeStyle = 'rgba(200,60,40,0.6)'; ctx.beginPath();
    for (let j = Math.max(0, k - 400); j <= k; j++) { const X = cx + s * run.x[j], Y = cy - s * run.y[j]; if (j === Math.max(0, k - 400)) ctx.moveTo(X, Y); else ctx.lineTo(X, Y); }
    ctx.stroke();
    const bx = cx + s * run.x[k], by = cy - s * run.y[k], br = s * run.ball_radius;
    ctx.fillStyle = '#f3b21b'; ctx.strokeStyle = '#7a5200'; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(bx, by, br, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    const a = run.spin[k]; ctx.beginPath(); ctx.moveTo(bx, by); ctx.lineTo(bx + br * Math.cos(a), by - br * Math.sin(a)); ctx.stroke();
    tlabel.textContent = 't = ' + run.t[k].toFixed(2) + ' s';
    slider.value = k;
  }
  // A continuous play clock: frames are 1/25 s apart, screen refreshes come faster.
  let clock = 0;
  function tick(ts) { if (!playing) return; if (last === null) last = ts; clock += (ts - last) / 1000; last = ts; while (k < run.t.length - 1 && run.t[k + 1] <= clock) k++; if (k >= run.t.length - 1) { playing = false; play.textContent = 'Play'; } draw(); if (playing) requestAnimationFrame(tick); }
  play.addEventListener('click', () => { playing = !playing; play.textContent = playing ? 'Pause' : 'Play'; if (playing) { if (k >= run.t.length - 1) k = 0; clock = run.t[k]; last = null; requestAnimationFrame(tick); } });
  slider.addEventListener('input', () => { k = parseInt(slider.value, 10); clock = run.t[k]; draw(); });
  select.addEventListener('change', () => { run = runs[parseInt(select.value, 10)]; k = 0; clock = 0; slider.max = run.t.length - 1; draw(); });
  slider.max = run.t.length - 1; draw();
})();
"""


def player_html(runs: list[dict[str, Any]]) -> str:
    """The animation widget: canvas, run selector, play/pause, slider and time display."""
    data = json.dumps(runs, separators=(",", ":"))
    return f"""
<div class="player">
  <canvas id="robot" width="560" height="560" aria-label="animation of the robot"></canvas>
  <div class="controls">
    <select id="run" aria-label="run"></select>
    <button id="play" type="button">Play</button>
    <input id="slider" type="range" min="0" max="0" value="0" step="1" aria-label="time">
    <span id="time">t = 0.00 s</span>
  </div>
</div>
<script id="anim-data" type="application/json">{data}</script>
<script>{PLAYER_JS}</script>
"""


def _render_frames(data: dict[str, Any], size: int = 400) -> list[Any]:
    from PIL import Image, ImageDraw

    contour = np.array(data["contour"])
    m = float(np.max(np.hypot(contour[:, 0], contour[:, 1]))) + 2 * data["ball_radius"]
    s = 0.42 * size / m
    cx = cy = size / 2
    frames = []
    xs, ys = np.array(data["x"]), np.array(data["y"])
    for k, th in enumerate(data["theta"]):
        img = Image.new("RGB", (size, size), "white")
        dr = ImageDraw.Draw(img)
        c, sn = math.cos(th), math.sin(th)
        pts = [(cx + s * (c * x - sn * y), cy - s * (sn * x + c * y)) for x, y in contour]
        dr.line([*pts, pts[0]], fill=(68, 68, 85), width=5)
        lo = max(0, k - 400)
        trace = [(cx + s * xs[j], cy - s * ys[j]) for j in range(lo, k + 1)]
        if len(trace) > 1:
            dr.line(trace, fill=(200, 60, 40), width=1)
        bx, by, br = cx + s * xs[k], cy - s * ys[k], s * data["ball_radius"]
        dr.ellipse(
            [bx - br, by - br, bx + br, by + br], fill=(243, 178, 27), outline=(122, 82, 0), width=2
        )
        a = data["spin"][k]
        dr.line(
            [(bx, by), (bx + br * math.cos(a), by - br * math.sin(a))], fill=(122, 82, 0), width=2
        )
        dr.text((8, 8), f"t = {data['t'][k]:.2f} s", fill=(0, 0, 0))
        frames.append(img)
    return frames


def write_animation(robot: Robot, run: SimulationResult, out: Path, label: str = "run") -> Path:
    """Write ``out`` as ``.gif`` (Pillow), ``.mp4`` (needs ffmpeg on the PATH) or ``.html``.

    Raises
    ------
    ValueError
        Unknown suffix, or ``.mp4`` without ffmpeg.
    """
    from butterfly_robot.io import check_new_file

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".html", ".gif", ".mp4"):
        raise ValueError(f"`--out` must end in .gif, .mp4 or .html, got {out.name!r}")
    # Before the frames are drawn: an existing file is never replaced.
    check_new_file(out, "animation file")
    data = animation_data(robot, run, label)
    if suffix == ".html":
        page = f"<!doctype html><html><head><meta charset='utf-8'><title>{label}</title></head><body>{player_html([data])}</body></html>"
        atomic_write_text(out, page)
    elif suffix == ".gif":
        frames = _render_frames(data)

        def write(fh: Any) -> None:
            frames[0].save(
                fh,
                format="GIF",
                save_all=True,
                append_images=frames[1:],
                duration=int(1000 / FPS),
                loop=0,
            )

        atomic_write(out, write)
    elif suffix == ".mp4":
        ffmpeg = shutil.which("ffmpeg")
        if ffmpeg is None:
            raise ValueError("writing .mp4 needs ffmpeg on the PATH; write a .gif or .html instead")
        frames = _render_frames(data)
        with tempfile.TemporaryDirectory() as tmp:
            for i, f in enumerate(frames):
                f.save(Path(tmp) / f"f{i:06d}.png")
            part = Path(tmp) / "out.mp4"
            subprocess.run(
                [
                    ffmpeg,
                    "-y",
                    "-loglevel",
                    "error",
                    "-framerate",
                    str(FPS),
                    "-i",
                    str(Path(tmp) / "f%06d.png"),
                    "-pix_fmt",
                    "yuv420p",
                    str(part),
                ],
                check=True,
            )
            mp4 = part.read_bytes()
            atomic_write(out, lambda fh: fh.write(mp4))
    return out
