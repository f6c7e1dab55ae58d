"""Camera recordings of SITL flights: the recorder, the replay source's clock, the index."""

import json
import time

import numpy as np
import pytest

from profiling.datasets import read_euroc
from sitl.recordings import RecordingError, flown_datasets, parse_camera, replay_sources, write_recording_index
from sitl.sensors.camera import DownwardCamera
from sitl.sensors.recorder import FrameRecorder, record_rendered_flight
from sitl.sensors.stream import REPLAY_MAX_LATE_S, ReplaySource


def _recording(tmp_path, drones=("d1", "d2"), t0=1000.0, frames=6, horizon_s=None):
    for i, d in enumerate(drones):
        record_rendered_flight(tmp_path / d, frames=frames, seed=i, t0_s=t0 - 1.0)
    write_recording_index(tmp_path, t0, list(drones), "m", horizon_s=horizon_s)
    return tmp_path


def test_frame_recorder_writes_each_frame_as_it_comes(tmp_path):
    cam = DownwardCamera(seed=0)
    rec = FrameRecorder(tmp_path / "d1", cam.camera)
    image = np.full((480, 640), 7, np.uint8)
    R = np.eye(3)
    rec.add(10.0, image, 1.5, np.array([1.0, 2.0, 1.5]), np.array([0.5, 0.0, 0.0]), R)
    # on disk before close (a crash loses nothing written)
    rows = (tmp_path / "d1" / "mav0" / "cam0" / "data.csv").read_text().splitlines()
    assert rows[1] == "10000000000,10000000000.png"
    rec.add(10.05, image, None, np.array([1.025, 2.0, 1.5]), np.array([0.5, 0.0, 0.0]), R)
    rec.close()
    d = read_euroc(tmp_path / "d1")
    assert len(d) == 2 and np.array_equal(d.load(0).image, image)  # png: lossless
    assert d.load(0).range_m == pytest.approx(1.5) and d.load(1).range_m is None
    assert np.allclose(d.ground_truth.T[1][:3, 3], [1.025, 2.0, 1.5])


def test_replay_with_an_offset_sends_frames_at_the_shifted_times(tmp_path):
    folder = record_rendered_flight(tmp_path / "f", frames=6, seed=0, t0_s=100.0)
    d = read_euroc(folder)
    offset = time.time() - 100.0 + 5.0  # frame 0 is due 5 s from now
    src = ReplaySource(d, offset_s=offset)
    src.begin(time.time())
    assert src.due(time.time()) == []
    out = src.due(d.timestamps[2] + offset + 1e-6)  # frames 0..2 are due, none late
    assert [round(t - offset, 6) for t, *_ in out] == [round(t, 6) for t in d.timestamps[:3]]
    late = d.timestamps[4] + offset + REPLAY_MAX_LATE_S + 0.01  # 3 and 4 are too late: skipped unread
    out = src.due(late)
    assert len(out) == 1 and src.skipped == 2 and src.done


def test_replay_sources_shift_each_drone_onto_the_new_t0(tmp_path):
    rec = _recording(tmp_path)
    sources = replay_sources(rec, ["d2", "d1"], t0_unix_s=1500.0)
    assert sources == [(str(rec / "d2"), 500.0), (str(rec / "d1"), 500.0)]
    assert replay_sources(tmp_path.parent / tmp_path.name, ["d1"], 1000.0)[0][1] == 0.0


def test_bad_recordings_are_refused_with_what_is_wrong(tmp_path):
    with pytest.raises(RecordingError, match="no recording.json"):
        replay_sources(tmp_path, ["d1"], 0.0)
    rec = _recording(tmp_path / "r")
    with pytest.raises(RecordingError, match=r"drone\(s\) d3 not in the recording \(it has d1, d2\)"):
        replay_sources(rec, ["d1", "d3"], 0.0)
    (rec / "d2" / "mav0" / "cam0" / "sensor.yaml").unlink()
    with pytest.raises(RecordingError, match="recording of d2: .*sensor.yaml"):
        replay_sources(rec, ["d1", "d2"], 0.0)
    (rec / "recording.json").write_text(json.dumps({"format": "something else", "t0_unix_s": 1.0}))
    with pytest.raises(RecordingError, match="format is 'something else'"):
        replay_sources(rec, ["d1"], 0.0)
    (rec / "recording.json").write_text("{not json")
    with pytest.raises(RecordingError, match="not JSON"):
        replay_sources(rec, ["d1"], 0.0)


def test_a_flights_datasets_are_its_drones_frames_over_the_plans_span(tmp_path):
    # frames at 999.00, 999.05, …: the take-off before t0 = 1000 s and the landing after the
    # 0.5 s plan are not what the estimator flew
    rec = _recording(tmp_path / "flight" / "camera", frames=40, horizon_s=0.5)
    d1, d2 = flown_datasets(tmp_path / "flight")
    assert (d1.name, d2.name) == ("flight/d1", "flight/d2")
    assert len(d1) == 11 and d1.timestamps[0] == pytest.approx(1000.0) and d1.timestamps[-1] == pytest.approx(1000.5)
    whole = read_euroc(rec / "d1")
    assert np.array_equal(d1.load(0).image, whole.load(20).image)  # frame 20 of the whole recording
    assert np.allclose(d1.ground_truth.T, whole.ground_truth.T)  # the whole recording's truth


def test_a_recording_without_its_span_is_not_profiled(tmp_path):
    rec = _recording(tmp_path / "old")
    with pytest.raises(RecordingError, match="no plan horizon_s .* record the flight again"):
        flown_datasets(rec)
    rec = _recording(tmp_path / "late", t0=2000.0, horizon_s=1.0)  # frames 1999.00–1999.25
    with pytest.raises(RecordingError, match=r"recording of d1: .*no frame between t = 2000.000 and 2001.000 s"):
        flown_datasets(rec)


def test_camera_option_is_render_or_replay():
    assert parse_camera("render") is None
    assert str(parse_camera("replay:out/a")) == "out/a"
    for bad in ("replay:", "rendered", "replay"):
        with pytest.raises(RecordingError, match="expected 'render' or 'replay:DIR'"):
            parse_camera(bad)
