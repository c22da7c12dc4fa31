"""The compression codec of each column chunk of a Parquet file, read from its footer in Python.

The results map refuses a results file whose columns are compressed with a codec of unbounded
ratio before pyarrow decodes a page (:mod:`viewer.panels.results_map`). pyarrow exposes the
codec through ``RowGroupMetaData.column(j)``, but that accessor aborts the whole process on
some malformed footers (pyarrow 26: an uncaught ``ParquetException`` for inconsistent size
statistics), so the footer is read here instead: the Thrift compact protocol (Apache Thrift,
"Thrift Compact Protocol" specification) of ``FileMetaData`` (Apache Parquet format,
``parquet.thrift``), bounded in depth and in size by the footer's bytes.
"""

from __future__ import annotations

import struct
from typing import Any

__all__ = ["CODECS", "FooterError", "chunk_codecs"]

#: ``CompressionCodec`` of parquet.thrift, by value.
CODECS = {0: "UNCOMPRESSED", 1: "SNAPPY", 2: "GZIP", 3: "LZO", 4: "BROTLI", 5: "LZ4",
          6: "ZSTD", 7: "LZ4_RAW"}  # fmt: skip
#: Deepest nesting of structs and lists read (FileMetaData's own is 5).
_MAX_DEPTH = 12
# Field ids of parquet.thrift: FileMetaData.row_groups, RowGroup.columns,
# ColumnChunk.meta_data, ColumnMetaData.path_in_schema and .codec.
_ROW_GROUPS, _COLUMNS, _META_DATA, _PATH, _CODEC = 4, 1, 3, 3, 4


class FooterError(ValueError):
    """The footer is not a plain (unencrypted) Parquet ``FileMetaData``."""


class _Reader:
    def __init__(self, buf: bytes) -> None:
        self.buf, self.pos = buf, 0

    def byte(self) -> int:
        if self.pos >= len(self.buf):
            raise FooterError("the footer ends early")
        b = self.buf[self.pos]
        self.pos += 1
        return b

    def varint(self) -> int:
        out = shift = 0
        while True:
            b = self.byte()
            out |= (b & 0x7F) << shift
            if not b & 0x80:
                return out
            shift += 7
            if shift > 63:
                raise FooterError("a varint of the footer is too long")

    def zigzag(self) -> int:
        v = self.varint()
        return (v >> 1) ^ -(v & 1)

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.buf):
            raise FooterError("the footer ends early")
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def value(self, ttype: int, depth: int) -> Any:
        if depth > _MAX_DEPTH:
            raise FooterError("the footer is nested too deep")
        if ttype in (1, 2):  # a bool in a struct field: its value is the type
            return ttype == 1
        if ttype == 3:
            return self.byte()
        if ttype in (4, 5, 6):
            return self.zigzag()
        if ttype == 7:
            return struct.unpack("<d", self.take(8))[0]
        if ttype == 8:
            return self.take(self.varint())
        if ttype in (9, 10):
            head = self.byte()
            size, etype = head >> 4, head & 0x0F
            if size == 15:
                size = self.varint()
            if size > len(self.buf) - self.pos + 1:  # each element takes a byte or more
                raise FooterError("a list of the footer is longer than the footer")
            if etype in (1, 2):  # bools in a list: one byte each
                return [self.byte() == 1 for _ in range(size)]
            return [self.value(etype, depth + 1) for _ in range(size)]
        if ttype == 11:
            size = self.varint()
            if size > len(self.buf) - self.pos:
                raise FooterError("a map of the footer is longer than the footer")
            kv = self.byte() if size else 0
            return [(self.value(kv >> 4, depth + 1), self.value(kv & 0x0F, depth + 1))
                    for _ in range(size)]  # fmt: skip
        if ttype == 12:
            return self.struct(depth + 1)
        raise FooterError(f"unknown Thrift type {ttype} in the footer")

    def struct(self, depth: int) -> dict[int, Any]:
        fields: dict[int, Any] = {}
        last = 0
        while True:
            head = self.byte()
            if head == 0:
                return fields
            delta, ttype = head >> 4, head & 0x0F
            fid = last + delta if delta else self.zigzag()
            fields[fid] = self.value(ttype, depth)
            last = fid


def chunk_codecs(data: bytes) -> list[dict[str, str]]:
    """For each row group of the Parquet file ``data``, column path -> codec name (``SNAPPY``,
    ``ZSTD``, ..., or ``unknown (N)``). :class:`FooterError` for a file that is not Parquet, an
    encrypted footer, or a footer that does not decode."""
    if len(data) < 12 or data[:4] != b"PAR1" or data[-4:] != b"PAR1":
        raise FooterError("no Parquet magic bytes (PAR1) at both ends")
    n = int.from_bytes(data[-8:-4], "little")
    if not 0 < n <= len(data) - 12:
        raise FooterError(f"the footer's length ({n}) does not fit the file")
    meta = _Reader(data[-8 - n : -8]).struct(0)
    out: list[dict[str, str]] = []
    for rg in meta.get(_ROW_GROUPS) or []:
        codecs: dict[str, str] = {}
        for chunk in (rg.get(_COLUMNS) or []) if isinstance(rg, dict) else []:
            md = chunk.get(_META_DATA) if isinstance(chunk, dict) else None
            if not isinstance(md, dict):
                raise FooterError("a column chunk has no metadata (an encrypted column?)")
            path = md.get(_PATH)
            if not isinstance(path, list) or not all(isinstance(p, bytes) for p in path):
                raise FooterError("a column chunk has no path")
            name = ".".join(p.decode("utf-8", "replace") for p in path)
            code = md.get(_CODEC)
            codecs[name] = CODECS.get(code, f"unknown ({code})") if isinstance(code, int) else "?"
        out.append(codecs)
    return out
