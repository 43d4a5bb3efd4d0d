"""The reader's own parser of chunk contents against the mcap library's."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from ckcm_ros.bag.mcap_writer import available_compressions
from ckcm_ros.bag.metadata import BagError
from ckcm_ros.bag.reader import _chunk_records

pytestmark = pytest.mark.unit

COMPRESSION = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD}


def _file(path: Path, compression: str) -> Path:
    """An MCAP file written by the mcap library: two schemas and channels, 400 messages.

    The second schema and channel are registered after 150 messages, so that their records come
    between messages in a later chunk than the first; the payloads vary in length, some are empty.
    """
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=2048, compression=COMPRESSION[compression])
        w.start(profile="ros2", library="test")
        channels = []
        for i in range(400):
            if i in (0, 150):
                k = len(channels)
                schema = w.register_schema(f"pkg/msg/T{k}", "ros2msg", b"float64 x\n")
                channels.append(w.register_channel(f"/t{k}", "cdr", schema, {"k": str(k)}))
            w.add_message(
                channels[i % len(channels)],
                log_time=1_000 + i,
                data=bytes(range(i % 37)),
                publish_time=2_000 + 3 * i,
                sequence=i,
            )
        w.finish()
    return path


def _chunks(path: Path) -> list[Chunk]:
    with open(path, "rb") as f:
        return [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]


@pytest.mark.parametrize(
    "compression", [c for c in ("none", "zstd") if c in available_compressions()]
)
def test_chunk_records_are_those_of_the_mcap_library(tmp_path, compression):
    chunks = _chunks(_file(tmp_path / "f.mcap", compression))
    assert len(chunks) > 3
    ours = [r for c in chunks for r in _chunk_records(c, tmp_path)]
    later = [[type(r).__name__ for r in _chunk_records(c, tmp_path)] for c in chunks[1:]]
    assert any("Channel" in kinds[1:-1] for kinds in later)  # a channel between messages
    if compression == "none":  # mcap's breakup_chunk needs mcap's own zstd support
        theirs = [r for c in chunks for r in breakup_chunk(c)]
        assert ours == theirs
    kinds = [type(r).__name__ for r in ours]
    assert kinds.count("Message") == 400 and kinds.count("Channel") == kinds.count("Schema") == 2
    messages = [r for r in ours if type(r).__name__ == "Message"]
    assert [(m.sequence, m.log_time, m.publish_time, len(m.data)) for m in messages] == [
        (i, 1_000 + i, 2_000 + 3 * i, i % 37) for i in range(400)
    ]


def test_a_chunk_cut_inside_a_record_is_a_bag_error(tmp_path):
    chunk = _chunks(_file(tmp_path / "f.mcap", "none"))[1]
    for cut in (1, 9, 20, len(chunk.data) - 1):
        short = Chunk(
            compression="",
            data=chunk.data[:cut],
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time,
            uncompressed_crc=0,
            uncompressed_size=cut,
        )
        with pytest.raises(BagError, match="corrupt chunk"):
            _chunk_records(short, tmp_path)
