"""Reading an uploaded photo from a request body: ``multipart/form-data`` or raw bytes.

A form is parsed by ``python-multipart`` (the parser Starlette's forms use) as its
chunks arrive, so an oversized upload is refused before it is held in memory whole.
The server takes one photo per request: a form with more than one file, or with more
than :data:`MAX_PARTS` parts, is refused, and so is a file name that is not a plain
name (control characters, longer than :data:`MAX_NAME` characters, ``.`` or ``..``).
"""

from __future__ import annotations

from collections.abc import AsyncIterator

from python_multipart.exceptions import FormParserError
from python_multipart.multipart import MultipartParser, parse_options_header

from ..errors import InputError

__all__ = ["MAX_NAME", "MAX_PARTS", "TooLargeError", "read_upload"]

#: the most parts (files and plain fields) a form may have
MAX_PARTS = 16
#: the longest file name, in characters
MAX_NAME = 255
#: the default name of an upload that has none
DEFAULT_NAME = "upload"


class TooLargeError(InputError):
    """The body is larger than allowed (answered 413)."""


async def read_upload(
    stream: AsyncIterator[bytes], content_type: str, name: str | None, limit: int
) -> tuple[bytes, str]:
    """``(file bytes, file name)`` from a request body: the one file of a multipart form,
    or the raw body (named ``name``, default ``upload``). :class:`TooLargeError` once the
    body passes ``limit`` bytes; :class:`InputError` for a malformed form, one with no
    file or more than one, an empty body, or a bad file name."""
    ctype, params = parse_options_header(content_type)
    form = _Form(params.get(b"boundary")) if ctype == b"multipart/form-data" else None
    chunks: list[bytes] = []
    size = 0
    async for chunk in stream:
        size += len(chunk)
        if size > limit:
            raise TooLargeError(f"the upload is larger than {limit:,} bytes")
        if form is None:
            chunks.append(chunk)
        else:
            form.write(chunk)
    if form is not None:
        return form.result()
    if not size:
        raise InputError("the request has no image (an empty body)")
    return b"".join(chunks), plain_name(name or DEFAULT_NAME)


def plain_name(name: str) -> str:
    """The last component of an uploaded file's name (``/`` and ``\\`` both separate),
    or :class:`InputError` naming it when it is not a plain file name."""
    base = name.replace("\\", "/").rsplit("/", 1)[-1]
    if any(ord(c) < 32 or ord(c) == 127 for c in base):
        raise InputError(f"the file name {name!r} has control characters")
    if len(base) > MAX_NAME:
        raise InputError(f"the file name is {len(base)} characters long; at most {MAX_NAME}")
    if base in (".", ".."):
        raise InputError(f"the file name {name!r} is not a file's name")
    return base or DEFAULT_NAME


class _Form:
    """The parser's callbacks: the headers of each part, the bytes of the file part."""

    def __init__(self, boundary: bytes | None) -> None:
        if not boundary:
            raise InputError("multipart/form-data without a boundary")
        try:
            self.parser = MultipartParser(
                boundary,
                {
                    "on_part_begin": self._part_begin,
                    "on_header_field": self._header_field,
                    "on_header_value": self._header_value,
                    "on_header_end": self._header_end,
                    "on_headers_finished": self._headers_finished,
                    "on_part_data": self._part_data,
                    "on_end": self._end,
                },
            )
        except FormParserError as e:
            raise InputError(f"multipart/form-data with a bad boundary: {e}") from None
        self.parts = 0
        self.field = bytearray()
        self.value = bytearray()
        self.disposition = b""
        self.in_file = False
        self.file: bytearray | None = None
        self.filename = ""
        self.ended = False

    def write(self, chunk: bytes) -> None:
        try:
            self.parser.write(chunk)
        except FormParserError as e:
            raise InputError(f"a malformed multipart body: {e}") from None

    def result(self) -> tuple[bytes, str]:
        if not self.ended:
            if self.parts == 0:
                raise InputError("a malformed multipart body (no opening boundary)")
            raise InputError("a truncated multipart body (no closing boundary)")
        if self.file is None:
            raise InputError("the multipart form holds no file")
        return bytes(self.file), self.filename

    def _part_begin(self) -> None:
        self.parts += 1
        if self.parts > MAX_PARTS:
            raise InputError(f"the multipart form has more than {MAX_PARTS} parts")
        self.disposition = b""
        self.in_file = False

    def _header_field(self, data: bytes, start: int, end: int) -> None:
        self.field += data[start:end]

    def _header_value(self, data: bytes, start: int, end: int) -> None:
        self.value += data[start:end]

    def _header_end(self) -> None:
        if self.field.strip().lower() == b"content-disposition":
            self.disposition = bytes(self.value)
        self.field.clear()
        self.value.clear()

    def _headers_finished(self) -> None:
        kind, params = parse_options_header(self.disposition.decode("latin-1"))
        if kind != b"form-data" or b"filename" not in params:
            return  # a plain field: its value is not needed
        if self.file is not None:
            raise InputError("the multipart form holds more than one file; send one per request")
        # browsers send the name's UTF-8 bytes as they are
        self.filename = plain_name(params[b"filename"].decode("utf-8", "replace"))
        self.file = bytearray()
        self.in_file = True

    def _part_data(self, data: bytes, start: int, end: int) -> None:
        if self.in_file:
            assert self.file is not None
            self.file += data[start:end]

    def _end(self) -> None:
        self.ended = True
