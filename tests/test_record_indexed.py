"""biggrasp.record.indexed: messages in the mcap library's order, with chunks decompressed ahead in threads."""

from __future__ import annotations

import numpy as np
import pytest

from biggrasp.record import Recorder, RunRecord


@pytest.fixture(scope="module")
def interleaved(tmp_path_factory):
    """A record whose chunks overlap in time (each flush ends a chunk; later chunks hold earlier messages),
    with ties in log time across chunks, on a JSON and an image topic."""
    path = tmp_path_factory.mktemp("indexed") / "interleaved.mcap"
    rng = np.random.default_rng(0)
    with Recorder(path, command="test", config={}, seed=0, argv=["test"]) as rec:
        for chunk in range(12):
            times = rng.integers(1_000, 1_000 + 400, size=9)  # every chunk spans much the same times
            for k, t in enumerate(times):
                rec.log_json("/a", {"chunk": chunk, "k": k}, time_ns=int(t), schema_name="test.A")
                if k % 3 == 0:
                    rec.log_depth("/img", rng.random((8, 6), dtype=np.float32), frame_id="camera", time_ns=int(t))
            rec.log_json("/a", {"chunk": chunk, "tie": True}, time_ns=1_200, schema_name="test.A")  # a tie in every chunk
            rec.flush()
    return path


def _mcap_order(path, topics=None):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.topic, m.log_time, bytes(m.data)) for _, c, m in make_reader(f, validate_crcs=True).iter_messages(topics=topics, log_time_order=True)]


def _ours(path, topics=None, workers=None):
    from mcap.reader import make_reader

    from biggrasp.record.indexed import indexed_messages

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        return [(c.topic, m.log_time, bytes(m.data)) for _, c, m in indexed_messages(f, summary, topics, workers=workers)]


def test_messages_come_in_the_mcap_readers_order_with_overlapping_chunks(interleaved):
    expected = _mcap_order(interleaved)
    times = [t for _, t, _ in expected]
    assert times == sorted(times) and len(expected) > 12 * 10
    from mcap.reader import make_reader

    with open(interleaved, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    overlapping = sum(b.message_start_time < a.message_end_time for a, b in zip(chunks, chunks[1:]))
    assert overlapping >= 5  # the case the heap merge is for
    for workers in (1, 2, 4):
        assert _ours(interleaved, workers=workers) == expected
    assert _ours(interleaved, ["/img"]) == _mcap_order(interleaved, ["/img"])
    assert _ours(interleaved, ["/a", "/run/info"]) == _mcap_order(interleaved, ["/a", "/run/info"])
    assert _ours(interleaved, ["/nothing"]) == []


def test_run_record_reads_a_cut_record_in_file_order_like_the_non_seeking_reader(interleaved, tmp_path):
    import io

    from mcap.reader import NonSeekingReader

    data = interleaved.read_bytes()
    for k in range(1, 12):
        cut = data[: len(data) * k // 12]
        path = tmp_path / f"cut{k}.mcap"
        path.write_bytes(cut)
        record = RunRecord(path)
        assert record.truncated
        ours = [(m.topic, m.log_time_ns) for m in record.messages()]
        theirs = []
        try:
            for _, c, m in NonSeekingReader(io.BytesIO(cut)).iter_messages(log_time_order=False):
                theirs.append((c.topic, m.log_time))
        except Exception:  # noqa: BLE001 - the reader raises at the cut; what it returned before counts
            pass
        assert ours == theirs


def test_a_changed_byte_in_a_chunk_stops_at_that_chunk_after_the_earlier_messages(interleaved, tmp_path):
    from mcap.reader import make_reader

    from biggrasp.record.reader import DamagedRecordError

    with open(interleaved, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    victim = chunks[6]
    data = bytearray(interleaved.read_bytes())
    data[victim.chunk_start_offset + victim.chunk_length - 20] ^= 0x10  # inside its compressed records
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    seen = []
    with pytest.raises(DamagedRecordError, match="damaged after"):
        for m in RunRecord(path).messages():
            seen.append(m.log_time_ns)
    assert seen == sorted(seen) and 0 < len(seen) < len(_mcap_order(interleaved))


def test_reused_chunk_buffers_give_the_same_messages_to_a_caller_that_copies_each(interleaved):
    from mcap.reader import make_reader

    from biggrasp.record.indexed import indexed_messages

    expected = _mcap_order(interleaved)
    with open(interleaved, "rb") as f:
        summary = make_reader(f).get_summary()
        for workers in (1, 2, 4):
            got = [(c.topic, m.log_time, bytes(m.data)) for _, c, m in indexed_messages(f, summary, None, workers=workers, reuse=True)]
            assert got == expected
        kept = [m.data for _, _, m in indexed_messages(f, summary, None, workers=1, reuse=True)]
    # views kept past the next message see their buffer written again: the reason RunRecord decodes each at once
    assert [bytes(d) for d in kept] != [d for _, _, d in expected]


def test_run_record_messages_kept_in_a_list_equal_the_mcap_readers_decoded_messages(interleaved):
    from mcap.reader import make_reader

    record = RunRecord(interleaved)
    kept = list(record.messages())  # every one decoded before the buffer of its chunk was written again
    decoders = {}
    expected = []
    with open(interleaved, "rb") as f:
        for schema, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=True):
            decode = decoders.get(channel.id)
            if decode is None:
                found = (fa.decoder_for(channel.message_encoding, schema) for fa in record._decoders())
                decode = decoders[channel.id] = next(d for d in found if d is not None)
            expected.append((channel.topic, message.log_time, decode(message.data)))
    assert len(kept) == len(expected)
    for m, (topic, log_time, data) in zip(kept, expected):
        assert (m.topic, m.log_time_ns) == (topic, log_time)
        assert m.data == data if isinstance(data, dict) else m.data.SerializeToString() == data.SerializeToString()
