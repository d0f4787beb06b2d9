"""iniVation AEDAT 4.0 (DV) recordings, decoded by ``dv-processing``.

* Stream: ``stream=`` names the event stream; by default the one named ``"events"``, else the only
  stream of event type (a file with several and none named ``"events"`` needs ``stream=``).
* Resolution: from the stream's metadata (``width=``/``height=`` override it).
* Time: int64 µs as stored, i.e. **absolute** (Unix epoch for DV recordings). ``relative_time=True`` in
  :func:`~ev2hands.events.readers.read_events` subtracts the first event's timestamp.
* Polarity: DV's true/1 = ON → +1, false/0 = OFF → -1.

Before handing the file to dv-processing the container is checked (version line, IOHeader, packet
headers up to the FileDataTable), so a truncated or damaged file gives a ``ValueError`` naming the file
and the byte offset instead of a C++ error; errors raised by dv-processing itself are also re-raised as
``ValueError``. Known limitation: dv-processing 2.0.4 can loop forever on an LZ4 packet whose *payload*
bytes are corrupt (headers intact); ``validate=True`` (default) decompresses every event packet once with
a bounds-checked LZ4 decoder first and raises on such packets.
"""

from __future__ import annotations

import os
import struct
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..stream import EventStream
from ._common import finalize_events
from ._lz4 import lz4_frame_check

__all__ = ["iter_aedat4_blocks", "read_aedat4", "scan_aedat4"]

VERSION_LINE = b"#!AER-DAT4.0\r\n"


def _flatbuffer_field(buf: bytes, table: int, index: int) -> int | None:
    """Absolute position of field ``index`` of the flatbuffer table at ``table`` (None when absent)."""
    vtable = table - struct.unpack_from("<i", buf, table)[0]
    vt_size = struct.unpack_from("<H", buf, vtable)[0]
    slot = 4 + 2 * index
    if slot + 2 > vt_size:
        return None
    offset = struct.unpack_from("<H", buf, vtable + slot)[0]
    return None if offset == 0 else table + offset


def scan_aedat4(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Check the AEDAT 4.0 container and list its packets without decompressing them.

    Returns ``{"compression": int, "streams": {id: {"name", "type"}}, "packets": [(offset, id, size)],
    "data_table": int}``; raises ``ValueError`` naming the file and offset on truncation or damage.
    """
    path = Path(path)
    source = str(path)
    file_size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(len(VERSION_LINE) + 4)
        if not head.startswith(VERSION_LINE):
            raise ValueError(f"{source}: not an AEDAT 4.0 file (missing '#!AER-DAT4.0' version line)")
        if len(head) < len(VERSION_LINE) + 4:
            raise ValueError(f"{source}: truncated AEDAT4 file (ends inside the IOHeader size)")
        header_size = struct.unpack_from("<i", head, len(VERSION_LINE))[0]
        if header_size <= 0 or len(VERSION_LINE) + 4 + header_size > file_size:
            raise ValueError(f"{source}: truncated or corrupt AEDAT4 IOHeader (size {header_size})")
        io_header = fh.read(header_size)
        try:
            root = struct.unpack_from("<I", io_header, 0)[0]
            pos_compression = _flatbuffer_field(io_header, root, 0)
            pos_table = _flatbuffer_field(io_header, root, 1)
            pos_info = _flatbuffer_field(io_header, root, 2)
            compression = (
                0 if pos_compression is None else struct.unpack_from("<i", io_header, pos_compression)[0]
            )
            data_table = -1 if pos_table is None else struct.unpack_from("<q", io_header, pos_table)[0]
            info_start = pos_info + struct.unpack_from("<I", io_header, pos_info)[0]
            info_len = struct.unpack_from("<I", io_header, info_start)[0]
            info = io_header[info_start + 4 : info_start + 4 + info_len].decode("utf-8")
            streams = _parse_info(info)
        except (struct.error, UnicodeDecodeError, ET.ParseError, TypeError) as err:
            raise ValueError(f"{source}: corrupt AEDAT4 IOHeader ({err})") from err
        end = data_table if data_table >= 0 else file_size
        if end > file_size:
            raise ValueError(
                f"{source}: truncated AEDAT4 file: FileDataTable expected at byte {end}, "
                f"file has {file_size} bytes"
            )
        packets = []
        pos = len(VERSION_LINE) + 4 + header_size
        while pos < end:
            fh.seek(pos)
            raw = fh.read(8)
            if len(raw) < 8:
                raise ValueError(f"{source}: truncated AEDAT4 file (packet header at byte {pos} cut off)")
            stream_id, size = struct.unpack("<ii", raw)
            if stream_id not in streams or size <= 0 or pos + 8 + size > end:
                what = "truncated" if pos + 8 + max(size, 0) > file_size else "corrupt"
                raise ValueError(
                    f"{source}: {what} AEDAT4 packet at byte {pos} (stream id {stream_id}, size {size}; "
                    f"declared streams {sorted(streams)}, data ends at byte {end})"
                )
            packets.append((pos, stream_id, size))
            pos += 8 + size
    return {"compression": compression, "streams": streams, "packets": packets, "data_table": data_table}


def _parse_info(info: str) -> dict[int, dict[str, str]]:
    root = ET.fromstring(info.rstrip("\x00"))
    streams: dict[int, dict[str, str]] = {}
    for out in root.iter("node"):
        if out.get("name") != "outInfo":
            continue
        for node in out.findall("node"):
            attrs = {a.get("key"): (a.text or "") for a in node.findall("attr")}
            if node.get("name", "").isdigit():
                streams[int(node.get("name", ""))] = {
                    "name": attrs.get("originalOutputName", ""),
                    "type": attrs.get("typeIdentifier", ""),
                }
    return streams


def _validate_payloads(path: Path, scan: dict[str, Any], stream_ids: set[int]) -> None:
    if scan["compression"] != 1:  # 1 = LZ4 (frame format); other codecs are left to dv-processing
        return
    with open(path, "rb") as fh:
        for pos, stream_id, size in scan["packets"]:
            if stream_id not in stream_ids:
                continue
            fh.seek(pos + 8)
            status = lz4_frame_check(np.frombuffer(fh.read(size), np.uint8))
            if status != 0:
                raise ValueError(
                    f"{path}: corrupt AEDAT4 event packet at byte {pos} "
                    f"(stream id {stream_id}, {size} bytes): "
                    f"LZ4 payload does not decode (error {status})"
                )


def _open(path: Path) -> Any:
    import dv_processing as dv

    try:
        return dv.io.MonoCameraRecording(str(path))
    except RuntimeError as err:
        raise ValueError(f"{path}: dv-processing cannot open the AEDAT4 file: {_first_line(err)}") from err


def _first_line(err: Exception) -> str:
    text = str(err).strip().splitlines()
    meaningful = [ln for ln in text if ln and not ln.lstrip()[:1].isdigit() and "Stacktrace" not in ln]
    return " ".join(meaningful[:2])[:300] if meaningful else type(err).__name__


def _select_stream(recording: Any, stream: str | None, source: str) -> str:
    names = list(recording.getStreamNames())
    event_streams = [n for n in names if recording.isStreamOfEventType(n)]
    if stream is not None:
        if stream not in names:
            raise ValueError(f"{source}: no stream named {stream!r}; streams in the file: {names}")
        if stream not in event_streams:
            raise ValueError(
                f"{source}: stream {stream!r} is not an event stream; event streams: {event_streams}"
            )
        return stream
    if "events" in event_streams:
        return "events"
    if len(event_streams) == 1:
        return event_streams[0]
    if not event_streams:
        raise ValueError(f"{source}: the AEDAT4 file has no event stream (streams: {names})")
    raise ValueError(f"{source}: several event streams {event_streams} and none named 'events'; pass stream=")


def iter_aedat4_blocks(
    path: str | os.PathLike[str],
    *,
    stream: str | None = None,
    width: int | None = None,
    height: int | None = None,
    out_of_bounds: str = "drop",
    sort: bool = True,
    validate: bool = True,
) -> Iterator[EventStream]:
    """One block per stored event packet (a few hundred to a few thousand events each)."""
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"{source}: no such file")
    scan = scan_aedat4(path)
    recording = _open(path)
    name = _select_stream(recording, stream, source)
    resolution = recording.getEventResolution(name)
    w = width or (int(resolution[0]) if resolution is not None else None)
    h = height or (int(resolution[1]) if resolution is not None else None)
    if w is None or h is None:
        raise ValueError(
            f"{source}: stream {name!r} has no resolution in its metadata; pass width= and height="
        )
    if validate:
        ids = {i for i, info in scan["streams"].items() if info["name"] == name} or set(scan["streams"])
        _validate_payloads(path, scan, ids)
    emitted = False
    index = 0
    while True:
        try:
            batch = recording.getNextEventBatch(name)
        except RuntimeError as err:
            raise ValueError(
                f"{source}: dv-processing failed while decoding events: {_first_line(err)}"
            ) from err
        if batch is None:
            break
        arr = batch.numpy()
        if not len(arr):
            continue
        emitted = True
        yield finalize_events(
            arr["x"], arr["y"], arr["timestamp"].astype(np.int64), np.where(arr["polarity"] > 0, 1, -1),
            w, h, source=f"{source} [packet {index}]", out_of_bounds=out_of_bounds, sort=sort,
        )  # fmt: skip
        index += 1
    if not emitted:
        yield EventStream.empty(w, h)


def read_aedat4(path: str | os.PathLike[str], **options: Any) -> EventStream:
    """Read the whole event stream of an AEDAT4 file; options as :func:`iter_aedat4_blocks`."""
    blocks = list(iter_aedat4_blocks(path, **options))
    stream = blocks[0] if len(blocks) == 1 else EventStream.concatenate(blocks)
    if len(blocks) > 1 and np.any(np.diff(stream.t) < 0):
        stream = finalize_events(
            stream.x, stream.y, stream.t, stream.p, stream.width, stream.height,
            source=str(path), sort=options.get("sort", True),
        )  # fmt: skip
    return stream
