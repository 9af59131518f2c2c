"""The CLI on the MuJoCo tasks: bad model files and video paths (exit 2, one line),
``vimpc run`` on a simulator task, ``vimpc render`` to a GIF."""

import ctypes.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from vimpc import cli  # noqa: E402
from vimpc.tasks.arm import ARM7_XML  # noqa: E402

SRC = Path(__file__).resolve().parents[1] / "src"
TINY = ["--set", "num_samples=4", "--set", "num_iterations=1", "--set", "horizon=3"]
ARM = ["--task", "arm7_reach", "--planner", "mppi"]


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def one_error_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("vimpc: error: ")
    return lines[0]


def test_a_missing_model_file_exits_2_naming_it(capsys, tmp_path):
    missing = tmp_path / "absent.xml"
    for command in ("run", "render"):
        argv = [command, *ARM, "--set", f"task.model_file={missing}"]
        if command == "render":
            argv += ["--out", tmp_path / "x.gif"]
        code, out, err = run(capsys, *argv)
        assert code == 2 and out == ""
        line = one_error_line(err)
        assert str(missing) in line and "does not exist" in line


def test_an_actuator_count_not_matching_the_planner_exits_2(capsys, tmp_path):
    six = tmp_path / "six.xml"
    six.write_text(
        ARM7_XML.read_text().replace(
            '    <velocity name="joint7" joint="joint7"/>\n', ""
        )
    )
    code, _, err = run(capsys, "run", *ARM, "--set", f"task.model_file={six}")
    assert code == 2
    line = one_error_line(err)
    assert "six.xml" in line and "has 6 actuators; the planner controls 7" in line


def test_an_unknown_backend_exits_2_naming_it(capsys):
    code, out, err = run(capsys, "run", *ARM, "--set", "task.backend=gpu")
    assert code == 2 and out == ""
    assert "backend must be one of native, mjx, got 'gpu'" in one_error_line(err)


def test_a_missing_mujoco_package_is_named(capsys, tmp_path, monkeypatch):
    copy = tmp_path / "arm.xml"  # a path not in the loader's cache
    copy.write_text(ARM7_XML.read_text())
    monkeypatch.setitem(sys.modules, "mujoco", None)
    code, _, err = run(capsys, "run", *ARM, "--set", f"task.model_file={copy}")
    assert code == 2
    assert "needs the mujoco package; pip install 'vimpc[mujoco]'" in one_error_line(
        err
    )


@pytest.mark.parametrize(
    "out, piece",
    [("clip.avi", "must end in .gif or .mp4"), ("clip", "must end in .gif or .mp4")],
)
def test_render_checks_the_video_path_first(capsys, tmp_path, out, piece):
    code, _, err = run(capsys, "render", *ARM, "--out", tmp_path / out)
    assert code == 2 and piece in one_error_line(err)
    assert list(tmp_path.iterdir()) == []


def test_render_mp4_without_ffmpeg_names_it(capsys, tmp_path, monkeypatch):
    import shutil

    monkeypatch.setattr(shutil, "which", lambda name: None)
    code, _, err = run(capsys, "render", *ARM, "--out", tmp_path / "clip.mp4")
    assert code == 2 and "needs the ffmpeg program" in one_error_line(err)


def test_render_refuses_a_jax_task(capsys, tmp_path):
    argv = ["render", "--task", "pointmass_wall", "--planner", "mppi"]
    code, _, err = run(capsys, *argv, "--out", tmp_path / "clip.gif")
    assert code == 2 and "does not run in MuJoCo" in one_error_line(err)


def test_render_without_the_gl_library_names_the_package(tmp_path):
    if ctypes.util.find_library("OSMesa"):
        pytest.skip("OSMesa is installed here")
    # A fresh process: MuJoCo reads MUJOCO_GL when it is imported.
    proc = subprocess.run(
        [sys.executable, "-m", "vimpc.cli", "render", *ARM, *TINY]
        + ["--set", "task.episode_length=1", "--out", str(tmp_path / "c.gif")],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(SRC), "MUJOCO_GL": "osmesa"},
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    line = one_error_line(proc.stderr)
    assert "MUJOCO_GL=osmesa" in line and "libosmesa6" in line
    assert not (tmp_path / "c.gif").exists()


@pytest.mark.slow
def test_run_and_render_the_arm(capsys, tmp_path):
    length = ["--set", "task.episode_length=2"]
    code, out, err = run(
        capsys,
        "run",
        *ARM,
        *TINY,
        *length,
        "--episodes",
        "1",
        "--json",
        "--out",
        tmp_path / "run",
    )
    assert code == 0, err
    summary = json.loads(out)
    assert summary["task"] == "arm7_reach" and len(summary["returns"]) == 1
    clip = tmp_path / "clip.gif"
    code, out, err = run(
        capsys,
        "render",
        *ARM,
        *TINY,
        *length,
        "--width",
        "64",
        "--height",
        "48",
        "--out",
        clip,
        "--json",
    )
    assert code == 0, err
    result = json.loads(out)
    from PIL import Image

    with Image.open(clip) as image:
        # The reset and every step: episode_length + 1 frames of the asked size.
        assert (
            (image.n_frames, image.size)
            == (3, (64, 48))
            == (result["frames"], (64, 48))
        )
