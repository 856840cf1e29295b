"""Check a trace's MCAP container: a missing, truncated, corrupt or foreign file is one :class:`TraceError`.

:func:`read_records` reads every record of a file and checks every checksum, the summary's too
(the footer's ``summary_crc``, which the MCAP reader leaves unchecked), and that the file ends
exactly at its footer and closing magic (no trailing bytes, not two files joined).
:func:`read_metadata` reads the ``ast_toolkit.trace`` metadata record alone, from the summary.
Whatever the MCAP reader, the decompressor or the operating system raises on a bad file becomes one
:class:`~ast_toolkit.traces.record.TraceError` that names the file and what is wrong. Nothing read
from a file is ever unpickled or evaluated.
"""

from __future__ import annotations

import contextlib
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import zstandard
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from ast_toolkit.traces.record import FORMAT, METADATA_NAME, TraceError

_MAX_RECORD_BYTES = 1 << 30
_MAGIC = b"\x89MCAP0\r\n"
#: The footer record: opcode (1 byte), length (8), summary_start and summary_offset_start (8 each),
#: summary_crc (4).
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4


@dataclass
class Records:
    """Every record of an MCAP file that a trace is read from, by kind.

    Attributes:
        schemas: schema id -> schema.
        channels: channel id -> channel.
        messages: channel id -> its messages, in file order.
        attachments: attachment name -> attachment.
        metadata: metadata record name -> its key -> value strings.
    """

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: dict[int, list[Message]] = field(default_factory=dict)
    attachments: dict[str, Attachment] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)


@contextlib.contextmanager
def _reading(path: Path, corrupt: str = "corrupt MCAP file") -> Iterator[None]:
    """Turn what reading a bad file raises into one :class:`TraceError` naming the file."""
    try:
        yield
    except TraceError:
        raise
    except FileNotFoundError:
        raise TraceError(f"{path}: trace file not found") from None
    except IsADirectoryError:
        raise TraceError(f"{path}: is a folder, not a trace file") from None
    except InvalidMagic:
        raise TraceError(f"{path}: not an MCAP file (it does not start and end with the MCAP magic bytes)") from None
    except EndOfFile:
        raise TraceError(f"{path}: truncated MCAP file (it ends in the middle, before its footer)") from None
    except CRCValidationError as err:
        raise TraceError(f"{path}: corrupt MCAP file: a checksum does not match ({err})") from None
    except OSError as err:
        raise TraceError(f"{path}: cannot read the file ({err.strerror or err})") from None
    except (McapError, ValueError, struct.error, EOFError, RuntimeError, IndexError, KeyError,
            zstandard.ZstdError) as err:
        raise TraceError(f"{path}: {corrupt} ({type(err).__name__}: {err})") from None


def _check_ending(path: Path, f: BinaryIO, size: int) -> None:
    """The file ends exactly with its footer record and the closing magic, and the summary's
    checksum matches.

    The MCAP reader reads a footer's summary offsets without checking them, and skips the summary
    when reading the file through: a byte changed there would go unnoticed (and mislead a seeking
    reader, a viewer's, about where the chunks are). Per the MCAP specification, the footer's
    ``summary_crc`` is the CRC-32 of every byte from the summary section's start up to, and not
    including, the ``summary_crc`` field itself; 0 means none was computed (every trace writer here
    computes it). A trace always has a summary section (its metadata index, statistics, chunk
    indexes).

    Raises:
        TraceError: the last bytes are not a footer and the magic, the footer points outside the
            file, there is no summary section, or its checksum does not match.
    """
    footer_at = size - len(_MAGIC) - _FOOTER_BYTES
    if footer_at < len(_MAGIC):
        raise TraceError(f"{path}: truncated MCAP file ({size} bytes: shorter than its magic bytes and footer)")
    f.seek(footer_at)
    tail = f.read(_FOOTER_BYTES + len(_MAGIC))
    opcode, length, summary_start, _, summary_crc = struct.unpack("<BQQQI", tail[:_FOOTER_BYTES])
    if tail[_FOOTER_BYTES:] != _MAGIC or opcode != Opcode.FOOTER or length != _FOOTER_BYTES - 9:
        raise TraceError(f"{path}: corrupt MCAP file: it does not end with a footer record and the MCAP magic bytes")
    if summary_start == 0:
        raise TraceError(f"{path}: corrupt MCAP file: its footer points to no summary section (a trace has one)")
    if not len(_MAGIC) < summary_start <= footer_at:
        raise TraceError(f"{path}: corrupt MCAP file: its footer points outside the file (summary at byte "
                         f"{summary_start} of {size})")
    if summary_crc:
        f.seek(summary_start)
        covered = f.read(footer_at + _FOOTER_BYTES - 4 - summary_start)
        crc = zlib.crc32(covered)
        if crc != summary_crc:
            raise TraceError(f"{path}: corrupt MCAP file: the summary section's checksum does not match "
                             f"(footer 0x{summary_crc:08x}, computed 0x{crc:08x})")


def read_records(path: Path) -> Records:
    """Every record of the file, checksums checked.

    The file must end where its first footer's closing magic ends (so no trailing bytes, and not
    two MCAP files one after the other), and the summary's checksum must match.

    Raises:
        TraceError: the file is missing, not MCAP, truncated or corrupt; the message names the file
            and what is wrong.
    """
    rec = Records()
    with _reading(path), open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        footer = in_summary = False
        try:
            for r in StreamReader(f, validate_crcs=True, record_size_limit=_MAX_RECORD_BYTES).records:
                if isinstance(r, Message):
                    rec.messages.setdefault(r.channel_id, []).append(r)
                elif isinstance(r, Channel):
                    rec.channels[r.id] = r
                elif isinstance(r, Schema):
                    rec.schemas[r.id] = r
                elif isinstance(r, Attachment):
                    rec.attachments[r.name] = r
                elif isinstance(r, Metadata):
                    rec.metadata[r.name] = dict(r.metadata)
                elif isinstance(r, DataEnd):
                    in_summary = True
                elif isinstance(r, Footer):
                    footer = True
        except (McapError, ValueError, struct.error, EOFError, RuntimeError, IndexError, KeyError):
            if in_summary:  # a damaged summary record: its checksum says so, if the file still ends right
                _check_ending(path, f, size)
            raise
        if not footer:
            raise TraceError(f"{path}: truncated MCAP file (no footer)")
        end = f.tell()  # where the footer's closing magic ends
        if end != size:
            f.seek(end)
            what = ("another MCAP file: two files joined?" if f.read(len(_MAGIC)) == _MAGIC
                    else "stray bytes")
            raise TraceError(f"{path}: corrupt MCAP file: {size - end} bytes follow its footer ({what}); "
                             "a trace ends with its footer and the closing magic bytes")
        _check_ending(path, f, size)
    return rec


def trace_metadata(path: Path, metadata: dict[str, dict[str, str]]) -> dict[str, str]:
    """The ``ast_toolkit.trace`` record among a file's metadata records (name -> key -> value).

    Raises:
        TraceError: there is none, or it is not of this format: an MCAP file, but not a trace.
    """
    meta = metadata.get(METADATA_NAME)
    if meta is None or meta.get("format") != FORMAT:
        raise TraceError(
            f"{path}: an MCAP file, but not an ast_toolkit trace (no {METADATA_NAME!r} metadata record)"
        )
    return meta


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``ast_toolkit.trace`` metadata record alone, from the file's summary (fast: no messages read).

    Raises:
        TraceError: missing file, not MCAP, no summary, or not an ast_toolkit trace.
    """
    path = Path(path)
    with _reading(path, "truncated or corrupt MCAP file"), open(path, "rb") as f:
        f.seek(0)
        if f.read(len(_MAGIC)) != _MAGIC:
            raise InvalidMagic(b"")
        _check_ending(path, f, os.fstat(f.fileno()).st_size)
        f.seek(0)
        records = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    return trace_metadata(path, records)
