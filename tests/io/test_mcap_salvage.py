"""Cut-off MCAP bags (a recorder killed mid-write): refused in one line, or salvaged to the last whole chunk.

The bags are written by rosbags' own writer (uncompressed and zstd chunks) and cut at byte offsets;
what must come back is taken from the intact file's chunk index, read by rosbags' reader.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapReader

from wam.errors import InputError
from wam.io.ros.bag import BagReader, time_msg, typestore
from wam.io.ros.pointcloud2 import make_pointcloud2

CLOUDS = 24  # 16k-point clouds, about 256 kB each: the 1 MiB chunks hold a few each


def _write(path: Path, compression: str) -> None:
    ts = typestore()
    T = ts.types
    rng = np.random.default_rng(3)
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression == "zstd":
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        cloud_c = writer.add_connection("/lidar/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
        joint_c = writer.add_connection("/joints", "sensor_msgs/msg/JointState", typestore=ts)
        for k in range(CLOUDS * 10):
            t_ns = k * 50_000_000
            js = T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=time_msg(t_ns), frame_id=""),
                name=["boom", "bucket"],
                position=np.array([0.01 * k, -0.02 * k]),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            writer.write(joint_c, t_ns, ts.serialize_cdr(js, js.__msgtype__))
            if k % 10 == 5:
                xyz = rng.normal(size=(3, 16_384)).astype(np.float32)
                cloud = make_pointcloud2(
                    {"x": xyz[0], "y": xyz[1], "z": xyz[2], "i": xyz[0]}, frame_id="lidar", stamp_ns=t_ns
                )
                writer.write(cloud_c, t_ns, ts.serialize_cdr(cloud, cloud.__msgtype__))


@pytest.fixture(scope="module", params=["none", "zstd"])
def written(request, tmp_path_factory):
    """An intact bag, its messages in order, and its chunks as rosbags' index gives them."""
    bag = tmp_path_factory.mktemp(f"mcap-{request.param}") / "bag"
    _write(bag, request.param)
    (mcap,) = bag.glob("*.mcap")
    index = McapReader(mcap)
    index.open()
    chunks = [(c.chunk_start_offset, c.chunk_length, sum(c.channel_count.values())) for c in index.chunks]
    index.close()
    assert len(chunks) >= 4, "the bag should span several chunks"
    with BagReader(bag) as reader:
        messages = [(topic, t, bytes(data)) for topic, t, data in reader.raw(reader.topics)]
    return bag, mcap.name, messages, chunks, "" if request.param == "none" else request.param


def _cut(written, tmp_path, offset: int, *, metadata: bool = True) -> Path:
    bag, name = written[:2]
    out = tmp_path / f"cut-{offset}"
    shutil.copytree(bag, out)
    data = (out / name).read_bytes()
    (out / name).write_bytes(data[:offset])
    if not metadata:  # a recorder killed before it wrote metadata.yaml
        (out / "metadata.yaml").unlink()
    return out


def _offsets(chunks, size):
    """Offsets to cut at: inside chunks, exactly at a chunk's end, one byte short of it, in the summary."""
    start, length, _ = chunks[2]
    return [
        chunks[1][0] + chunks[1][1] // 3,
        start + length // 2,
        start + length,
        start + length - 1,
        chunks[-1][0] + 100,
        size - 30,
    ]


def test_cut_bag_is_refused_in_one_line_naming_the_file(written, tmp_path):
    _, name, _, chunks, _ = written
    cut = _cut(written, tmp_path, chunks[1][0] + 1000)
    with pytest.raises(InputError) as err:
        BagReader(cut)
    msg = str(err.value)
    assert "\n" not in msg and str(cut / name) in msg and "--salvage" in msg


def test_salvage_reads_every_complete_chunk_and_nothing_after(written, tmp_path):
    bag, name, messages, chunks, _ = written
    size = (bag / name).stat().st_size
    for offset in _offsets(chunks, size):
        cut = _cut(written, tmp_path, offset)
        whole = [c for c in chunks if c[0] + c[1] <= offset]
        expected = messages[: sum(c[2] for c in whole)]
        with BagReader(cut, salvage=True) as reader:
            got = [(topic, t, bytes(data)) for topic, t, data in reader.raw(reader.topics)]
            (report,) = reader.salvaged
        assert got == expected, f"cut at byte {offset}"
        assert report.messages == len(expected) and report.chunks == len(whole)
        assert report.file_bytes == offset and report.kept_bytes <= offset
        assert report.end_ns == expected[-1][1]
        line = report.describe()
        assert str(cut / name) in line and f"{len(expected)} messages" in line
        assert f"{offset - report.kept_bytes:,} bytes" in line


def test_salvage_without_metadata_yaml_and_of_a_lone_file(written, tmp_path):
    _, name, messages, chunks, _ = written
    offset = chunks[3][0] + 10
    n = sum(c[2] for c in chunks[:3])
    lone = _cut(written, tmp_path / "f", offset) / name
    for path in (_cut(written, tmp_path, offset, metadata=False), lone):
        with BagReader(path, salvage=True) as reader:
            assert reader.topics == {"/lidar/points": "sensor_msgs/msg/PointCloud2",
                                     "/joints": "sensor_msgs/msg/JointState"}
            got = [(topic, t, bytes(data)) for topic, t, data in reader.raw(["/joints"])]
        assert got == [m for m in messages[:n] if m[0] == "/joints"]


def test_salvage_of_an_intact_bag_reads_it_whole(written):
    bag, _, messages, _, _ = written
    with BagReader(bag, salvage=True) as reader:
        assert reader.salvaged == []
        assert len(list(reader.raw(reader.topics))) == len(messages)


def test_nothing_to_salvage(written, tmp_path):
    chunks = written[3]
    with pytest.raises(InputError, match="nothing to salvage"):
        BagReader(_cut(written, tmp_path, chunks[0][0] + 50), salvage=True)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    with pytest.raises(InputError, match=r"junk\.mcap"):
        BagReader(junk, salvage=True)


def test_a_time_span_reads_only_the_chunks_it_overlaps(written, tmp_path):
    """Messages of [start, stop) only, and a chunk outside the span is never read (here: damaged)."""
    bag, name, messages, chunks, _ = written
    times = sorted({t for _, t, _ in messages})
    start, stop = times[len(times) // 2], times[-10]

    def span(path, **kw):
        with BagReader(path, **kw) as reader:
            return [(tp, t, bytes(d)) for tp, t, d in reader.raw(reader.topics, start_ns=start, stop_ns=stop)]

    damaged = tmp_path / "damaged"
    shutil.copytree(bag, damaged)
    data = bytearray((damaged / name).read_bytes())
    # The first chunk's data from its start (a zstd frame's magic, or the first record's opcode).
    first = chunks[0][0] + 9 + 28 + 4 + len(written[4]) + 8
    data[first : first + 4000] = b"\xff" * 4000
    (damaged / name).write_bytes(bytes(data))
    with pytest.raises(InputError, match="truncated or corrupt"), BagReader(damaged) as reader:
        list(reader.raw(reader.topics))
    assert span(damaged) == [m for m in messages if start <= m[1] < stop]
    # The same on a salvaged (cut) bag: the span within what the cut kept.
    offset = chunks[-2][0] + 10
    kept = messages[: sum(c[2] for c in chunks[:-2])]
    assert span(_cut(written, tmp_path, offset), salvage=True) == [m for m in kept if start <= m[1] < stop]


def test_salvage_stops_at_a_damaged_chunk(written, tmp_path):
    """A chunk that does not decompress or parse ends what is kept, as a cut would."""
    _, name, messages, chunks, compression = written
    cut = _cut(written, tmp_path, chunks[-1][0] + 10)
    data = bytearray((cut / name).read_bytes())
    start = chunks[2][0] + 9 + 28 + 4 + len(compression) + 8
    data[start : start + 64] = b"\xff" * 64
    (cut / name).write_bytes(bytes(data))
    with BagReader(cut, salvage=True) as reader:
        got = [(topic, t, bytes(d)) for topic, t, d in reader.raw(reader.topics)]
        (report,) = reader.salvaged
    assert got == messages[: chunks[0][2] + chunks[1][2]]
    assert report.kept_bytes == chunks[2][0] and "damaged" in report.stop
