"""``qolo view``: the pause/step keys, bad input, and under Xvfb a real window that draws Qolo."""

from __future__ import annotations

import os
import queue
import select
import shutil
import subprocess
import sys
import threading

import numpy as np
import pytest

from experiments.cli import main
from experiments.viewer import KEY_RIGHT, KEY_SPACE, PauseControl, ViewerOptions

XVFB = shutil.which("Xvfb")
XDOTOOL = shutil.which("xdotool")
WAIT_S = 240.0  # generous: a shared 2-core machine renders the window in software (llvmpipe)


def test_space_pauses_and_resumes_right_steps_once_while_paused():
    c = PauseControl()
    assert c.take_step() and c.take_step()  # running: every loop iteration steps
    c.on_key(KEY_SPACE)
    assert c.paused and not c.take_step()
    c.on_key(KEY_RIGHT)
    c.on_key(KEY_RIGHT)
    assert c.take_step() and c.take_step() and not c.take_step()  # one step per key press
    c.on_key(KEY_SPACE)
    assert not c.paused and c.take_step()
    c.on_key(KEY_RIGHT)  # ignored while running: nothing queued for the next pause
    c.on_key(KEY_SPACE)
    assert not c.take_step()
    c.on_key(ord("A"))  # other keys belong to the viewer (camera, rendering flags)
    assert c.paused and not c.take_step()


def test_viewer_options_validated():
    with pytest.raises(ValueError, match="speed"):
        ViewerOptions(speed=0.0)
    with pytest.raises(ValueError, match="max_steps"):
        ViewerOptions(max_steps=-1)


def test_view_bad_input_exits_2(capsys):
    assert main(["view", "no_such_scenario"]) == 2
    assert "no_such_scenario" in capsys.readouterr().err
    assert main(["view", "demo_crowd_follow", "--speed", "0"]) == 2
    assert main(["view", "thesis_ch6_static_ellipses", "--crowd-count", "3"]) == 2
    assert "--crowd-count" in capsys.readouterr().err
    # --seed is the key `seed`, refused as `qolo run` refuses it (before any window opens)
    assert main(["view", "demo_crowd_follow", "--seed", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "seed" in err and ">= 0" in err, err


def _start_xvfb():
    read_fd, write_fd = os.pipe()
    proc = subprocess.Popen([XVFB, "-displayfd", str(write_fd), "-screen", "0", "960x720x24",
                             "-nolisten", "tcp"], pass_fds=(write_fd,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write_fd)
    number = b""
    while not number.endswith(b"\n"):  # read the whole line: closing early kills Xvfb (SIGPIPE)
        ready, _, _ = select.select([read_fd], [], [], 60.0)
        chunk = os.read(read_fd, 64) if ready else b""
        if not chunk:
            break
        number += chunk
    number = number.decode().strip()
    os.close(read_fd)
    if not number:
        proc.kill()
        proc.wait()
        raise AssertionError("Xvfb did not report a display within 60 s")
    return proc, f":{number}"


def _qolo_accent_pixels(rgb: np.ndarray) -> np.ndarray:
    """Mask of Qolo's orange seat and backrest (material qolo_accent, rgba 0.9 0.35 0.1): red
    dominant, green 0.2–0.6 of red, little blue; pedestrians (yellow), the target (green), the
    floor (blue) and obstacles (brown, bluer) fall outside it."""
    r, g, b = (rgb[..., i].astype(float) for i in range(3))
    return (r > 120) & (g > 0.2 * r) & (g < 0.6 * r) & (b < 0.3 * r)


@pytest.mark.skipif(XVFB is None or XDOTOOL is None,
                    reason="needs Xvfb and xdotool (Debian xvfb, xdotool; apt-packages.txt): "
                           "the viewer opens a GLFW window on an X display")
def test_view_draws_qolo_in_an_x_window_and_pauses_and_steps(tmp_path):
    from PIL import ImageGrab

    xvfb, display = _start_xvfb()
    env = {**os.environ, "DISPLAY": display, "MUJOCO_GL": "glfw"}  # GLFW for this process only
    proc = subprocess.Popen(
        [sys.executable, "-m", "experiments.cli", "view", "demo_crowd_follow", "--max-steps", "5",
         "--crowd-count", "3"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, cwd=tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    lines: "queue.Queue[str]" = queue.Queue()
    def read():
        for line in proc.stdout:
            lines.put(line.rstrip())
        lines.put(None)  # the viewer exited

    threading.Thread(target=read, daemon=True).start()
    seen = []

    def wait_for(text):
        while True:
            try:
                line = lines.get(timeout=WAIT_S)
            except queue.Empty:
                raise AssertionError(f"no {text!r} from qolo view; output: {seen}") from None
            if line is None:
                raise AssertionError(f"qolo view exited (code {proc.wait()}) before {text!r}; "
                                     f"output: {seen}")
            seen.append(line)
            if text in line:
                return

    def xdotool(*args):
        subprocess.run([XDOTOOL, *args], env=env, check=True, timeout=30)

    try:
        wait_for("paused at step 5")
        shot = np.asarray(ImageGrab.grab(xdisplay=display).convert("RGB"))
        x0, y0, x1, y1 = ImageGrab.grab(xdisplay=display).getbbox()  # the window (rest is black)
        assert x1 - x0 > 200 and y1 - y0 > 200, (x0, y0, x1, y1)
        # the camera tracks Qolo: its seat is drawn around the middle of the window
        cx, cy, hw, hh = (x0 + x1) // 2, (y0 + y1) // 2, (x1 - x0) // 8, (y1 - y0) // 8
        centre = _qolo_accent_pixels(shot[cy - hh:cy + hh, cx - hw:cx + hw])
        assert centre.sum() >= 40, f"{centre.sum()} Qolo-coloured pixels in the middle"
        everywhere = _qolo_accent_pixels(shot)
        assert everywhere.sum() < 4 * centre.sum()  # and nothing else on screen has its colour
        # keys go to the window under the pointer (Xvfb runs no window manager)
        xdotool("mousemove", str(cx), str(cy))
        xdotool("key", "Right")
        wait_for("paused at step 6")
        xdotool("key", "space")
        wait_for("running at step 6")
        xdotool("key", "space")
        wait_for("paused at step")
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        xvfb.terminate()
        xvfb.wait(timeout=30)


def test_view_without_a_display_fails_with_one_line(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "glfw"
    r = subprocess.run([sys.executable, "-m", "experiments.cli", "view", "demo_crowd_follow"],
                       env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs a desktop display" in lines[0], r.stderr


def test_perception_overlay_draws_scan_points_obstacles_and_target():
    import mujoco

    from experiments.envs.dmc import load
    from experiments.viewer import _draw_perception

    env = load("demo_crowd_follow", seed=0, action_mode="residual", observations=("twist",),
               crowd_count=3)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(2, np.float32))
    info = env.core.last_stack_info
    scn = mujoco.MjvScene(env.physics.model.ptr, maxgeom=2000)
    _draw_perception(scn, info)
    kinds = [int(scn.geoms[i].type) for i in range(scn.ngeom)]
    spheres = kinds.count(int(mujoco.mjtGeom.mjGEOM_SPHERE))
    discs = kinds.count(int(mujoco.mjtGeom.mjGEOM_CYLINDER))
    n_points = len(info["scan_points"])
    assert n_points > 0 and spheres >= min(n_points, 360) // 2  # subsampled scan returns
    assert discs == len(info["obstacles"])
    assert info["target"] is not None and info["target"].visible  # the target's marker is a sphere too
    _draw_perception(scn, None)  # no pipeline output: the overlay is cleared
    assert scn.ngeom == 0
    env.close()
