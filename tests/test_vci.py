"""The VCI datasets' layout: read, summarised and written, on fixtures made by the simulator.

The real datasets are never in the repository (they carry no licence); these tests write
simulated episodes in their layout.
"""

import json
import re

import numpy as np
import pytest

from vpi_marl import run_episode, vci
from vpi_marl.cli import main

#: The simulator's rate: one frame per step of 0.1 s.
SIM_FPS = 10.0


def simulated_clip(seed: int, track_id: int = 0) -> tuple[vci.Track, vci.Track]:
    """One simulated episode as a pedestrian and a vehicle track (frames = steps)."""
    steps = run_episode(seed=seed, record=True).trajectory
    frames = np.arange(1, len(steps) + 1)
    pedestrian = vci.Track(track_id, frames, np.array([step["ped"] for step in steps]))
    vehicle = np.array([[s, 1.6, 0.0, v] for s, v in (step["veh"] for step in steps)])
    return pedestrian, vci.Track(track_id, frames, vehicle)


@pytest.fixture
def dut_clone(tmp_path):
    """Two crosswalk clips (two episodes each) and a shared-space clip, DUT's names."""
    for clip, seeds in (("intersection_01", (0, 1)), ("intersection_02", (2, 3))):
        tracks = [simulated_clip(seed, i) for i, seed in enumerate(seeds)]
        vci.write_clip(tmp_path, clip, [p for p, _ in tracks], [v for _, v in tracks])
    pedestrian, vehicle = simulated_clip(4)
    vci.write_clip(tmp_path, "roundabout_01", [pedestrian], [vehicle])
    return tmp_path


def test_written_tracks_read_back_exactly(tmp_path):
    pedestrian, vehicle = simulated_clip(0, track_id=7)
    vci.write_clip(tmp_path, "intersection_05", [pedestrian], [vehicle])
    (clip,) = vci.read_dataset("dut", tmp_path, fps=SIM_FPS).clips
    assert (clip.name, clip.scene) == ("intersection_05", "crosswalk")
    for read, written in ((clip.pedestrians[0], pedestrian), (clip.vehicles[0], vehicle)):
        assert read.id == 7
        assert np.array_equal(read.frames, written.frames)
        assert np.array_equal(read.states, written.states)


def test_the_summary_counts_tracks_and_takes_each_tracks_median_speed(dut_clone):
    facts = vci.summary(vci.read_dataset("dut", dut_clone, fps=SIM_FPS))
    assert (facts["clips"], facts["pedestrians"], facts["vehicles"]) == (3, 5, 5)
    medians = {}
    for seed in range(5):
        pedestrian, _ = simulated_clip(seed)
        medians[seed] = np.median(np.hypot(pedestrian.states[:, 2], pedestrian.states[:, 3]))
    crosswalk = [medians[seed] for seed in range(4)]
    assert facts["scenes"]["crosswalk"]["walking_speed"] == {
        "mean": pytest.approx(np.mean(crosswalk)),
        "std": pytest.approx(np.std(crosswalk, ddof=1)),
        "tracks": 4,
    }
    shared = facts["scenes"]["shared space"]
    assert (shared["clips"], shared["walking_speed"]["tracks"]) == (1, 1)
    assert shared["walking_speed"]["std"] is None  # one track has no spread
    assert facts["walking_speed"]["mean"] == pytest.approx(np.mean(list(medians.values())))


def test_tracks_shorter_than_two_seconds_are_left_out_of_the_walking_speeds(tmp_path):
    pedestrian, _ = simulated_clip(0)
    short = vci.Track(1, pedestrian.frames[:15], pedestrian.states[:15])  # 1.4 s at 10 fps
    medium = vci.Track(2, pedestrian.frames[:25], pedestrian.states[:25])  # 2.4 s at 10 fps
    vci.write_clip(tmp_path, "intersection_01", [pedestrian, short, medium])
    dataset = vci.read_dataset("dut", tmp_path, fps=SIM_FPS)
    assert len(dataset.clips[0].pedestrians) == 3
    assert len(vci.walking_speeds(dataset)["crosswalk"]) == 2
    # at the dataset's own 23.98 fps the 25 frames last 1.0 s: the frame rate counts
    assert len(vci.walking_speeds(vci.read_dataset("dut", tmp_path))["crosswalk"]) == 1


def test_citr_scenes_are_the_folders_and_a_pedestrian_only_clip_has_no_vehicle_file(tmp_path):
    pedestrian, vehicle = simulated_clip(0)
    vci.write_clip(tmp_path, "vci_front/front_interaction_01", [pedestrian], [vehicle])
    vci.write_clip(tmp_path, "p2p_uni/unidirection_no_vehicle_01", [pedestrian])
    dataset = vci.read_dataset("citr", tmp_path)
    assert dataset.fps == 29.97
    assert {clip.scene: len(clip.vehicles) for clip in dataset.clips} == {
        "p2p_uni": 0,
        "vci_front": 1,
    }
    assert dataset.missing == ()


def test_a_clip_without_its_pedestrian_file_is_reported_not_fatal(dut_clone):
    (dut_clone / vci.TRACKS_DIR / "roundabout_01_traj_ped_filtered.csv").unlink()
    dataset = vci.read_dataset("dut", dut_clone, fps=SIM_FPS)
    assert dataset.missing == ("data/trajectories_filtered/roundabout_01_traj_ped_filtered.csv",)
    assert vci.summary(dataset)["pedestrians"] == 4


def test_bad_input_names_what_is_wrong(tmp_path, dut_clone):
    with pytest.raises(ValueError, match=r"dataset = 'ind': expected one of \['citr', 'dut'\]"):
        vci.read_dataset("ind", dut_clone)
    with pytest.raises(ValueError, match=r"fps = 0: expected a frame rate > 0"):
        vci.read_dataset("dut", dut_clone, fps=0)
    with pytest.raises(ValueError, match=r"no such directory \(a clone of the dut dataset\)"):
        vci.read_dataset("dut", tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"not the layout of the VCI datasets \(clone github"):
        vci.read_dataset("dut", tmp_path / "empty")
    file = dut_clone / vci.TRACKS_DIR / "intersection_01_traj_ped_filtered.csv"
    lines = file.read_text().splitlines()
    file.write_text("\n".join([lines[0].replace("vx_est", "xv_est"), *lines[1:]]))
    with pytest.raises(
        ValueError,
        match=r"intersection_01_traj_ped_filtered.csv: columns .* \(missing \['vx_est'\]\)",
    ):
        vci.read_dataset("dut", dut_clone)
    for row, message in [
        ("0,2,ped,1.0,x,0.0,0.0", "line 3: y_est = 'x': expected a finite number"),
        ("0,2,ped,1.0,nan,0.0,0.0", "line 3: y_est = 'nan': expected a finite number"),
        ("0.5,2,ped,1.0,1.0,0.0,0.0", "line 3: id = '0.5': expected an integer"),
        ("0,2.5,ped,1.0,1.0,0.0,0.0", "line 3: frame = '2.5': expected an integer"),
        ("0,2,ped,1.0,1.0", "line 3: vx_est = '': expected a finite number"),
    ]:
        file.write_text("\n".join([lines[0], lines[1], row]))
        with pytest.raises(ValueError, match=f"filtered.csv, {re.escape(message)}"):
            vci.read_dataset("dut", dut_clone)
    file.write_text("")
    with pytest.raises(ValueError, match=r"filtered.csv: empty file; expected the header"):
        vci.read_dataset("dut", dut_clone)
    file.write_bytes(b"id,frame\xff")
    with pytest.raises(ValueError, match=r"filtered.csv: not UTF-8 text"):
        vci.read_dataset("dut", dut_clone)


def test_a_byte_order_mark_and_windows_line_ends_are_read(tmp_path):
    pedestrian, _ = simulated_clip(0)
    (file,) = vci.write_clip(tmp_path, "intersection_01", [pedestrian])
    file.write_bytes(b"\xef\xbb\xbf" + file.read_bytes().replace(b"\n", b"\r\n"))
    (clip,) = vci.read_dataset("dut", tmp_path, fps=SIM_FPS).clips
    assert np.array_equal(clip.pedestrians[0].states, pedestrian.states)


def test_the_command_prints_the_summary_as_tables_or_json(dut_clone, capsys):
    argv = ["data", "summary", "--dataset", "dut", str(dut_clone), "--fps", "10"]
    assert main([*argv, "--json"]) == 0
    facts = json.loads(capsys.readouterr().out)
    assert facts == json.loads(
        json.dumps(vci.summary(vci.read_dataset("dut", dut_clone, fps=SIM_FPS)))
    )
    assert {"pedestrians", "vehicles", "walking_speed"} <= set(facts)
    assert set(facts["walking_speed"]) >= {"mean", "std"}
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("dut at 10 fps: 3 clips, 5 pedestrian and 5 vehicle tracks")
    assert "crosswalk" in out and "shared space" in out


def test_the_command_exits_2_for_a_wrong_path(tmp_path, capsys):
    assert main(["data", "summary", "--dataset", "citr", str(tmp_path / "nowhere")]) == 2
    assert "no such directory" in capsys.readouterr().err
