"""Animations (GIF with no extra, MP4 with the video extra); episode --video and --plot."""

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vpi_marl.cli import main
from vpi_marl.params import make_params
from vpi_marl.rendering import Renderer
from vpi_marl.video import VideoWriter, write_video


def frames(count, shape=(32, 48, 3)):
    rng = np.random.default_rng(0)
    out = []
    for n in range(count):
        frame = np.zeros(shape, dtype=np.uint8)
        frame[:, : 4 * (n + 1)] = rng.integers(0, 255, size=3, dtype=np.uint8)
        out.append(frame)
    return out


def test_gif_is_written_with_every_frame_and_the_frame_rate(tmp_path):
    path = write_video(frames(5), tmp_path / "out.gif", fps=10)
    with Image.open(path) as image:
        assert image.format == "GIF" and image.n_frames == 5
        assert image.size == (48, 32)
        assert image.info["duration"] == 100  # [ms], 1 / fps
        image.seek(4)
        last = np.asarray(image.convert("RGB"))
    assert np.array_equal(last, frames(5)[4])  # a few flat colours survive the palette


def test_gif_needs_no_video_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio", None)
    write_video(frames(2), tmp_path / "out.GIF", fps=4)
    with Image.open(tmp_path / "out.GIF") as image:
        assert image.n_frames == 2 and image.info["duration"] == 250


def test_mp4_is_written_with_every_frame(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="the video extra")
    import imageio.v2 as imageio

    renderer = Renderer(make_params("paper"))
    shape = (renderer.height, renderer.width, 3)
    path = write_video(frames(7, shape), tmp_path / "out.mp4", fps=10)
    count, seconds = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert count == 7 and seconds == pytest.approx(0.7, abs=0.05)
    with imageio.get_reader(path) as reader:
        first = reader.get_data(0)
        assert reader.get_meta_data()["fps"] == pytest.approx(10.0)
    assert first.shape == shape  # unscaled: the frame height is a multiple of 16


def test_mp4_without_the_extra_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio", None)
    with pytest.raises(ImportError, match=r"pip install 'vpi-marl\[video\]'"):
        VideoWriter(tmp_path / "out.mp4", fps=10)
    assert not (tmp_path / "out.mp4").exists()


@pytest.mark.parametrize(
    ("path", "fps", "message"),
    [
        ("out.avi", 10, r"suffix '\.avi'; expected one of \['\.gif', '\.mp4'\]"),
        ("out", 10, r"suffix ''"),
        ("out.gif", 0, "fps = 0"),
        ("out.gif", float("nan"), "fps = nan"),
        ("out.gif", "10", "fps = '10'"),
    ],
)
def test_bad_path_or_frame_rate_is_a_clear_error(tmp_path, path, fps, message):
    with pytest.raises(ValueError, match=message):
        VideoWriter(tmp_path / path, fps)


def test_bad_frames_are_clear_errors(tmp_path):
    writer = VideoWriter(tmp_path / "out.gif", 10)
    with pytest.raises(ValueError, match=r"expected an \(H, W, 3\) uint8 array"):
        writer.append(np.zeros((4, 4, 3)))
    writer.append(frames(1)[0])
    with pytest.raises(ValueError, match="the first frame had"):
        writer.append(np.zeros((8, 8, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="no frames to write"):
        write_video([], tmp_path / "empty.gif", 10)
    assert not (tmp_path / "empty.gif").exists()


def test_episode_writes_video_and_plot(tmp_path, capsys):
    gif, png = tmp_path / "episode.gif", tmp_path / "episode.png"
    argv = ["episode", "--vehicle", "vkc", "--seed", "3", "--set", "time_limit=2.0"]
    argv += ["--video", str(gif), "--plot", str(png), "--json"]
    assert main(argv) == 0
    metrics = json.loads(capsys.readouterr().out)
    renderer = Renderer(make_params("paper"))
    with Image.open(gif) as image:
        # the initial state and one frame per step, at real time (1 / dt)
        assert image.n_frames == metrics["steps"] + 1 == 21
        assert image.size == (renderer.width, renderer.height)
        assert image.info["duration"] == 100
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("controller", ["oac", "mpc"])
def test_plot_works_for_any_built_in_controller(tmp_path, capsys, controller):
    png = tmp_path / f"{controller}.png"
    assert main(["episode", "--vehicle", controller, "--plot", str(png)]) == 0
    assert f"plot written to {png}" in capsys.readouterr().out
    with Image.open(png) as image:
        assert image.size[0] > 500 and image.size[1] > 500


def test_episode_fps_option(tmp_path, capsys):
    gif = tmp_path / "fast.gif"
    argv = ["episode", "--set", "time_limit=0.5", "--video", str(gif), "--fps", "25"]
    assert main(argv) == 0
    assert "(6 frames, 25 fps)" in capsys.readouterr().out
    with Image.open(gif) as image:
        assert image.n_frames == 6 and image.info["duration"] == 40


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--video", "out.webm"], "expected one of ['.gif', '.mp4']"),
        (["--video", "out.gif", "--fps", "-1"], "fps = -1.0"),
        (["--plot", "out.pdf"], "--plot 'out.pdf': expected a .png file"),
        (["--fps", "20"], "--fps 20 without --video"),
        (["--vehicle", "learned", "--plot", "out.png"], "takes RL actions"),
    ],
)
def test_episode_bad_video_or_plot_exits_2(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(["episode", *argv]) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_episode_mp4_without_the_extra_exits_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "imageio", None)
    assert main(["episode", "--video", str(tmp_path / "out.mp4")]) == 2
    assert "pip install 'vpi-marl[video]'" in capsys.readouterr().err


def test_the_visualisation_page_examples_run(tmp_path, monkeypatch):
    page = Path(__file__).parent.parent / "docs" / "visualisation.md"
    blocks = re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.DOTALL)
    assert len(blocks) == 3
    monkeypatch.chdir(tmp_path)
    for block in blocks:
        exec(block, {})
    assert list(tmp_path.iterdir()) == []  # the examples clean up after themselves


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_an_error_mid_episode_leaves_no_file(tmp_path, suffix):
    if suffix == ".mp4":
        pytest.importorskip("imageio_ffmpeg", reason="the video extra")
    path = tmp_path / f"out{suffix}"
    renderer = Renderer(make_params("paper"))
    shape = (renderer.height, renderer.width, 3)
    with pytest.raises(RuntimeError, match="policy failed"), VideoWriter(path, 10) as writer:
        for frame in frames(3, shape):
            writer.append(frame)
        raise RuntimeError("policy failed")
    assert not path.exists()
