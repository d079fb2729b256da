"""The ros2 profile's rosbag2 folders (relattr_viz/mcapio/ros2/bag.py): an independent reader
(rosbags) decodes them whole, localize reads them with the same results as the default profile,
bad bags are refused in one line, and a bag output is whole or absent."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from relattr_viz.conversion.describer import load_describer
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import McapFormatError, OutputError
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.mcapio.ros2.encoder import MESSAGE_TYPES, TF_STATIC_TOPIC
from relattr_viz.runs.localize import localize
from relattr_viz.sources.nclt.session import locate_session
from tests.conftest import ConvertedSample
from tests.helpers.cli import cli, sole_error_line
from tests.helpers.faults import snapshot
from tests.helpers.localization import SMALL
from tests.helpers.ros2 import typestore


@pytest.fixture(scope="module")
def ros2_sample(
    converted_sample: ConvertedSample, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, Path]:
    """The converted sample's two sessions again, in the ros2 profile (same options and model)."""
    base = tmp_path_factory.mktemp("ros2-sample")
    describer = load_describer()
    outs = []
    for date in converted_sample.dates:
        out = base / date
        convert_session(
            locate_session(converted_sample.root, date),
            out,
            ConvertOptions(scale=1.0, workers=1, profile="ros2"),
            model=describer,
        )
        outs.append(out)
    return outs[0], outs[1]


# -- the bag, read by rosbags --------------------------------------------------------------------


@pytest.mark.slow
def test_rosbags_lists_and_decodes_every_message(
    ros2_sample: tuple[Path, Path], converted_sample: ConvertedSample
) -> None:
    from rosbags.rosbag2 import Reader

    bag = ros2_sample[0]
    assert sorted(p.name for p in bag.iterdir()) == sorted(["metadata.yaml", f"{bag.name}_0.mcap"])
    store = typestore()
    with SessionReader(converted_sample.database) as ref:
        frames = ref.frames()
        gps = ref.gps()
        desc = ref.descriptors()
        jpegs = dict(ref.images())
    n = len(frames)
    # no intrinsics known; positives by radius (real positions): no /positives
    written = {t: v for t, v in MESSAGE_TYPES.items() if t not in ("/camera/camera_info", "/positives")}
    expected_counts = {t: n for t in written} | {TF_STATIC_TOPIC: 1, "/gps/fix": len(gps.utime)}
    with Reader(bag) as reader:
        listed = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert listed == {t: (written[t], expected_counts[t]) for t in written}
        assert reader.message_count == sum(expected_counts.values())
        assert reader.start_time == int(frames.utime[0]) * 1000
        assert reader.end_time == int(frames.utime[-1]) * 1000 + 1  # rosbags' end is exclusive
        qos = {c.topic: c.ext.offered_qos_profiles[0].durability.name for c in reader.connections}
        assert qos[TF_STATIC_TOPIC] == "TRANSIENT_LOCAL" and qos["/pose"] == "VOLATILE"
        seen: dict[str, int] = {}
        for conn, t, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)  # type: ignore[attr-defined]
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
            head = msg.transforms[0].header if conn.msgtype == "tf2_msgs/msg/TFMessage" else msg.header
            assert head.stamp.sec * 10**9 + head.stamp.nanosec == t  # header stamps = frame times
            i = int(np.searchsorted(frames.utime, t // 1000))
            assert frames.utime[i] * 1000 == t
            if conn.topic == "/camera/image/compressed":
                assert msg.format == "jpeg" and bytes(msg.data) == jpegs[int(frames.utime[i])]
                assert msg.header.frame_id == "lb3_cam5"
            elif conn.topic == "/pose":
                assert msg.header.frame_id == "map"
                p = msg.pose.position
                assert (p.x, p.y, p.z) == (frames.xyz[i, 1], frames.xyz[i, 0], -frames.xyz[i, 2])
            elif conn.topic == "/tf":
                (tf,) = msg.transforms
                assert (tf.header.frame_id, tf.child_frame_id) == ("map", "base_link")
            elif conn.topic == TF_STATIC_TOPIC:
                (tf,) = msg.transforms
                assert (tf.header.frame_id, tf.child_frame_id) == ("base_link", "lb3_cam5")
            elif conn.topic == "/place_class":
                assert msg.class_id == frames.class_id[i]
            elif conn.topic == "/descriptors":
                np.testing.assert_array_equal(msg.attribute_scores, desc.scores[i])
                assert bytes(msg.feature_f16) == desc.features[i].astype("<f2").tobytes()
            elif conn.topic == "/gps/fix":
                j = int(np.searchsorted(gps.utime, t // 1000))
                assert (msg.latitude, msg.longitude) == (gps.latitude[j], gps.longitude[j])
    assert seen == expected_counts


# -- localize: the same results from either profile -----------------------------------------------


@pytest.mark.slow
def test_localize_gives_the_same_results_from_both_profiles(
    ros2_sample: tuple[Path, Path], converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    from rerun.chunk import RrdReader

    from relattr_viz.stages.record import RecordOptions, run_record

    a = localize(converted_sample.database, converted_sample.queries, SMALL)
    b = localize(ros2_sample[0], ros2_sample[1], SMALL)
    assert a.results.to_dict() == b.results.to_dict()
    # the recordings of both runs show the same entities, and the same images (read from the bag)
    rrds = [
        run_record(run, RecordOptions(rrd=tmp_path / f"{i}.rrd", trial=0, method="rrs"))
        for i, run in enumerate((a, b))
    ]
    paths = [set(RrdReader(r).store().schema().entity_paths()) for r in rrds if r is not None]
    assert len(paths) == 2 and paths[0] == paths[1]
    rows = [0, 5, len(a.database.descriptors) - 1]
    assert a.database.jpeg(rows) == b.database.jpeg(rows)
    with SessionReader(converted_sample.database) as fa, SessionReader(ros2_sample[0]) as rb:
        ta, tb = fa.frames(), rb.frames()
        np.testing.assert_array_equal(ta.xyz, tb.xyz)
        np.testing.assert_allclose(ta.quat_xyzw, tb.quat_xyzw, atol=1e-15)
        assert {k: v for k, v in fa.info.metadata.items() if k != "created_utc"} == {
            k: v for k, v in rb.info.metadata.items() if k != "created_utc"
        }
    # the .mcap inside the folder reads the same as the folder
    with SessionReader(ros2_sample[0] / f"{ros2_sample[0].name}_0.mcap") as r:
        np.testing.assert_array_equal(r.frames().utime, tb.utime)


# -- bad bags and outputs ------------------------------------------------------------------------


def _copy_bag(src: Path, dest: Path) -> Path:
    shutil.copytree(src, dest)
    (dest / f"{src.name}_0.mcap").rename(dest / f"{dest.name}_0.mcap")
    meta = dest / "metadata.yaml"
    meta.write_text(meta.read_text().replace(f"{src.name}_0.mcap", f"{dest.name}_0.mcap"))
    return dest


def _edit_metadata(bag: Path, edit: object) -> None:
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    edit(doc["rosbag2_bagfile_information"])  # type: ignore[operator]
    meta.write_text(yaml.safe_dump(doc, sort_keys=False))


BAD_BAGS = {
    "count-disagrees": "messages on /pose here",
    "topic-missing-from-yaml": "lacks /tf_static, which the .mcap holds",
    "span-disagrees": "time span",
    "not-yaml": "not valid YAML",
    "no-metadata": "not a rosbag2",
    "sqlite-storage": "only MCAP bags",
    "mcap-missing": "not in the folder",
    "truncated-mcap": "truncated",
    "foreign-bag": "lacks channels",
    "topics-missing": "lacks channels /camera/image/compressed",
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(BAD_BAGS))
def test_bad_bags_are_one_line_errors_and_nothing_is_written(
    ros2_sample: tuple[Path, Path], tmp_path: Path, case: str
) -> None:
    bag = _copy_bag(ros2_sample[0], tmp_path / "bag")
    mcap = bag / "bag_0.mcap"
    if case == "count-disagrees":
        _edit_metadata(bag, lambda i: i["topics_with_message_count"][1].update(message_count=3))
    elif case == "topic-missing-from-yaml":
        _edit_metadata(
            bag,
            lambda i: i.update(
                topics_with_message_count=[
                    t
                    for t in i["topics_with_message_count"]
                    if t["topic_metadata"]["name"] != TF_STATIC_TOPIC
                ]
            ),
        )
    elif case == "span-disagrees":
        _edit_metadata(bag, lambda i: i["duration"].update(nanoseconds=5))
    elif case == "not-yaml":
        (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    elif case == "no-metadata":
        (bag / "metadata.yaml").unlink()
    elif case == "sqlite-storage":
        _edit_metadata(bag, lambda i: i.update(storage_identifier="sqlite3"))
    elif case == "mcap-missing":
        mcap.unlink()
    elif case == "truncated-mcap":
        data = mcap.read_bytes()
        mcap.write_bytes(data[: len(data) // 2])
    else:  # a bag of another tool: rosbags writes one, with only some of the topics
        shutil.rmtree(bag)
        _foreign_bag(bag, ros2_sample[0], with_image=case == "foreign-bag")
    before = snapshot(bag)
    with pytest.raises(McapFormatError) as ei, SessionReader(bag) as r:
        r.frames()
    assert BAD_BAGS[case] in str(ei.value) and str(bag) in str(ei.value)
    results = tmp_path / "results.json"
    sole_error_line(cli("localize", bag, ros2_sample[1], "--trials", 1, "--out", results), str(bag))
    assert not results.exists()
    assert snapshot(bag) == before


def _foreign_bag(dest: Path, like: Path, *, with_image: bool) -> None:
    """A bag written by rosbags: the sample's poses only (and its images, when asked)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    keep = {"/pose"} | ({"/camera/image/compressed", "/place_class"} if with_image else set())
    with Writer(dest, version=8, storage_plugin=StoragePlugin.MCAP) as w, SessionReader(like) as r:
        ts = r.frames().utime[:3]
        conns = {}
        for topic in sorted(keep):
            if topic == "/place_class":
                continue
            conns[topic] = w.add_connection(topic, MESSAGE_TYPES[topic], typestore=store)

        Header = store.types["std_msgs/msg/Header"]
        Time = store.types["builtin_interfaces/msg/Time"]
        for u in ts:
            sec, ns = divmod(int(u) * 1000, 10**9)
            h = Header(stamp=Time(sec=sec, nanosec=ns), frame_id="map")
            if "/pose" in conns:
                P = store.types["geometry_msgs/msg/PoseStamped"]
                Pose = store.types["geometry_msgs/msg/Pose"]
                Pt = store.types["geometry_msgs/msg/Point"]
                Q = store.types["geometry_msgs/msg/Quaternion"]
                m = P(
                    header=h,
                    pose=Pose(position=Pt(x=1.0, y=2.0, z=0.0), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0)),
                )
                w.write(conns["/pose"], int(u) * 1000, store.serialize_cdr(m, MESSAGE_TYPES["/pose"]))
            if "/camera/image/compressed" in conns:
                C = store.types["sensor_msgs/msg/CompressedImage"]
                m = C(header=h, format="jpeg", data=np.frombuffer(b"\xff\xd8\xff", dtype=np.uint8))
                w.write(
                    conns["/camera/image/compressed"],
                    int(u) * 1000,
                    store.serialize_cdr(m, MESSAGE_TYPES["/camera/image/compressed"]),
                )
    (dest / f"{dest.name}.mcap").rename(dest / f"{dest.name}_0.mcap")
    meta = dest / "metadata.yaml"
    meta.write_text(meta.read_text().replace(f"{dest.name}.mcap", f"{dest.name}_0.mcap"))


def test_a_bag_output_is_a_folder_and_is_replaced_only_when_it_is_a_bag(
    make_session: object, tmp_path: Path
) -> None:
    s = make_session(n_frames=4, extra=False)  # type: ignore[operator]
    src = locate_session(s.root, s.date)
    opts = ConvertOptions(scale=1.0, workers=1, profile="ros2")
    with pytest.raises(OutputError, match=r"ends in \.mcap"):
        convert_session(src, tmp_path / "x.mcap", opts)
    out = tmp_path / "bag"
    summary = convert_session(src, out, opts)
    assert summary.frames_written == 4 and (out / "bag_0.mcap").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no partial left
    with pytest.raises(OutputError, match="already exists"):
        convert_session(src, out, opts)
    convert_session(src, out, opts, force=True)  # a bag is replaced with force
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(OutputError, match="never replaced"):
        convert_session(src, other, opts, force=True)
    assert (other / "keep.txt").read_text() == "mine"
    # convert refuses a bad profile name before any work
    r = cli("convert", s.root, "-s", s.date, "--profile", "ros1", "-o", tmp_path / "y", "--no-descriptors")
    sole_error_line(r, "profile")
    assert not (tmp_path / "y").exists()


def test_many_session_helpers_and_grid_from_know_bag_folders(make_session: object, tmp_path: Path) -> None:
    from relattr_viz.cluster.plan import plan_jobs
    from relattr_viz.cluster.verify import check_output
    from relattr_viz.runs.matrix import collect_mcaps
    from relattr_viz.sources.types import read_reference

    s = make_session(n_frames=4, extra=False)  # type: ignore[operator]
    src = locate_session(s.root, s.date)
    ros2 = ConvertOptions(scale=1.0, workers=1, profile="ros2", created_utc="2026-01-01T00:00:00+00:00")
    jobs = plan_jobs([s.root], [s.date], False, tmp_path / "many", profile="ros2")
    assert [j.out for j in jobs] == [tmp_path / "many" / s.date]
    out = jobs[0].out
    convert_session(src, out, ros2)
    assert check_output(out, src, ros2, None) is None  # a rerun of convert-many skips it
    fox = ConvertOptions(scale=1.0, workers=1, created_utc=ros2.created_utc)
    assert "ros2 profile" in str(check_output(out, src, fox, None))
    convert_session(src, tmp_path / "many" / "other.mcap", fox)
    assert [p.name for p in collect_mcaps([tmp_path / "many"])] == [s.date, "other.mcap"]
    assert [p.name for p in collect_mcaps([out, tmp_path / "many" / "other.mcap"])] == [s.date, "other.mcap"]
    # --grid-from a bag folder: the query session shares its grid
    ref = read_reference(out)
    q = tmp_path / "q.mcap"
    convert_session(src, q, ConvertOptions(scale=1.0, workers=1, grid_from=out))
    with SessionReader(q) as r:
        assert r.info.grid == ref.grid


def test_convert_cli_writes_a_bag(
    make_session: object, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    s = make_session(n_frames=3, extra=False)  # type: ignore[operator]
    monkeypatch.chdir(tmp_path)
    r = cli("convert", s.root, "-s", s.date, "--profile", "ros2", "--no-descriptors", "--workers", 1)
    assert r.exit_code == 0, r.output
    bag = tmp_path / "session"  # the default output of the ros2 profile
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "session_0.mcap"]
    with SessionReader(bag) as reader:
        assert reader.profile == "ros2" and len(reader.frames()) == 3


def test_a_failed_bag_leaves_nothing(tmp_path: Path) -> None:
    from relattr_viz.atomic import atomic_folder

    out = tmp_path / "bag"
    with pytest.raises(RuntimeError), atomic_folder(out) as folder:
        (folder / "bag_0.mcap").write_bytes(b"half")
        raise RuntimeError("stopped")
    assert list(tmp_path.iterdir()) == []
    out.mkdir()
    (out / "metadata.yaml").write_text("old")
    with pytest.raises(RuntimeError), atomic_folder(out, force=True) as folder:
        raise RuntimeError("stopped")
    assert (out / "metadata.yaml").read_text() == "old"  # the older output stays when a rerun fails
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]
