"""Uploads (annotate/uploads.py): a photo from a multipart form or a raw body, read as its
chunks arrive, with the size, part-count and file-name refusals."""

from __future__ import annotations

import asyncio

import httpx
import pytest

from dad3dheads.annotate.uploads import MAX_NAME, MAX_PARTS, TooLargeError, read_upload
from dad3dheads.errors import InputError

PHOTO = bytes(range(256)) * 40 + b"\r\n--not-the-boundary\r\n" + b"\r\n\r\n" * 3


def _read(body: bytes, content_type: str, name=None, limit=10**6, chunk=None):
    size = chunk or max(1, len(body))

    async def stream():
        for i in range(0, len(body), size):
            yield body[i : i + size]

    return asyncio.run(read_upload(stream(), content_type, name, limit))


def _form(files, data=None) -> tuple[bytes, str]:
    """A body and content type as an HTTP client sends them."""
    req = httpx.Request("POST", "http://x/", files=files, data=data)
    return req.read(), req.headers["content-type"]


def _handmade(*parts: bytes, boundary=b"BOUNDARY", close=True) -> tuple[bytes, str]:
    body = b"".join(b"--" + boundary + b"\r\n" + p + b"\r\n" for p in parts)
    if close:
        body += b"--" + boundary + b"--\r\n"
    return body, f"multipart/form-data; boundary={boundary.decode()}"


def _file_part(filename: bytes, content: bytes = PHOTO, field=b"file") -> bytes:
    return (
        b'Content-Disposition: form-data; name="' + field + b'"; filename="' + filename + b'"\r\n'
        b"Content-Type: image/png\r\n\r\n" + content
    )


@pytest.mark.parametrize("chunk", [None, 1, 7, 4096])
def test_a_form_file_whatever_the_chunking(chunk):
    body, ctype = _form({"file": ("face.png", PHOTO, "image/png")}, data={"note": "x" * 50})
    assert _read(body, ctype, chunk=chunk) == (PHOTO, "face.png")


def test_names_as_browsers_send_them():
    for sent, kept in [
        ("Gesicht ü 顔.jpg".encode(), "Gesicht ü 顔.jpg"),
        (b"C:\\Users\\me\\face.png", "face.png"),
        (b"../../etc/face.png", "face.png"),
        (b"", "upload"),
    ]:
        assert _read(*_handmade(_file_part(sent))) == (PHOTO, kept), sent
    plain = b'Content-Disposition: form-data; name="note"\r\n\r\nhello'
    assert _read(*_handmade(plain, _file_part(b"a.png"))) == (PHOTO, "a.png")


def test_a_raw_body():
    assert _read(PHOTO, "application/octet-stream", "raw.png", chunk=100) == (PHOTO, "raw.png")
    assert _read(PHOTO, "image/png") == (PHOTO, "upload")
    assert _read(PHOTO, "image/png", "C:\\dir\\x.jpg") == (PHOTO, "x.jpg")
    with pytest.raises(InputError, match="empty body"):
        _read(b"", "image/png")


def test_the_size_limit_stops_the_stream():
    body, ctype = _form({"file": ("face.png", PHOTO, "image/png")})
    seen = []

    async def stream():
        for i in range(0, len(body), 1000):
            seen.append(i)
            yield body[i : i + 1000]

    with pytest.raises(TooLargeError, match="larger than 3,000 bytes"):
        asyncio.run(read_upload(stream(), ctype, None, 3000))
    assert len(seen) == 4  # refused at the chunk that passed the limit, not after the body
    with pytest.raises(TooLargeError):
        _read(PHOTO, "image/png", limit=len(PHOTO) - 1)


@pytest.mark.parametrize(
    ("body_type", "message"),
    [
        (_handmade(_file_part(b"a.png"), _file_part(b"b.png")), "more than one file"),
        (
            _handmade(*[b'Content-Disposition: form-data; name="f"\r\n\r\nv'] * (MAX_PARTS + 1)),
            f"more than {MAX_PARTS} parts",
        ),
        (_handmade(b'Content-Disposition: form-data; name="f"\r\n\r\nv'), "holds no file"),
        (_handmade(_file_part(b"a.png"), close=False), "truncated"),
        ((b"no boundary here at all", "multipart/form-data; boundary=B"), "malformed"),
        ((PHOTO, "multipart/form-data"), "without a boundary"),
        (_handmade(_file_part(b"a\x00b.png")), "control characters"),
        (_handmade(_file_part(b"a\x1b[31m.png")), "control characters"),
        (_handmade(_file_part(b"x" * (MAX_NAME + 1))), f"at most {MAX_NAME}"),
        (_handmade(_file_part(b"..")), "not a file's name"),
        (_handmade(_file_part(b"dir/.")), "not a file's name"),
    ],
)
def test_bad_forms_are_refused_by_name(body_type, message):
    body, ctype = body_type
    with pytest.raises(InputError, match=message) as e:
        _read(body, ctype)
    assert not isinstance(e.value, TooLargeError)


def test_a_form_just_under_the_part_limit_is_read():
    fields = [b'Content-Disposition: form-data; name="f"\r\n\r\nv'] * (MAX_PARTS - 1)
    assert _read(*_handmade(*fields, _file_part(b"a.png"))) == (PHOTO, "a.png")


def test_the_server_answers_bad_forms_with_422(client):
    two = {"a": ("a.png", b"x", "image/png"), "b": ("b.png", b"y", "image/png")}
    r = client.post("/api/images", files=two)
    assert r.status_code == 422 and "more than one file" in r.json()["detail"]
    r = client.post("/api/images?name=a%01b.png", content=b"x")
    assert r.status_code == 422 and "control characters" in r.json()["detail"]
    body, ctype = _handmade(_file_part(b"a.png"), close=False)
    r = client.post("/api/images", content=body, headers={"content-type": ctype})
    assert r.status_code == 422 and "truncated" in r.json()["detail"]
    assert len(client.get("/api/images").json()) == 3
