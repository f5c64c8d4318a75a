"""A raw-socket HTTP/1.1 client for hostile-client tests: it sends exactly the bytes it is
given (no framing of its own, no retries, no checks), so a test can send what no HTTP
library would -- two Content-Lengths, Content-Length beside Transfer-Encoding, bad chunk
sizes, a body that stops half way, requests pipelined and never read -- and read back
what the server answers: a response head and its body framed by Content-Length, by
chunks (RFC 9112, 7.1) or by the connection closing, or the connection closing first.

Every read is bounded by the socket's timeout (:class:`TimeoutError` when nothing comes);
a test never waits on a clock of its own.

Also here: request bytes for the service's queries, small crafted material files (MERL,
OpenEXR, ONNX) and a worker's resident memory from ``/proc``.
"""

from __future__ import annotations

import dataclasses
import json
import socket
import struct
import zlib

import numpy as np

#: longest head (status line and fields) this client reads before calling it malformed
HEAD_LIMIT = 1 << 20


class Closed(Exception):
    """The server closed (or reset) the connection before a whole response came."""


@dataclasses.dataclass
class Response:
    status: int
    reason: str
    headers: list[tuple[str, str]]
    body: bytes

    def header(self, name: str) -> str | None:
        """The value of field ``name`` (the first, case-insensitive), None when absent."""
        values = self.all(name)
        return values[0] if values else None

    def all(self, name: str) -> list[str]:
        return [v for k, v in self.headers if k.lower() == name.lower()]

    def json(self):
        return json.loads(self.body)

    def floats(self) -> np.ndarray:
        """A binary answer as (X-Count, columns) float32 rows."""
        rows = np.frombuffer(self.body, "<f4")
        count = int(self.header("x-count"))
        return rows.reshape(count, -1) if count else rows.reshape(0, 0)

    def __repr__(self) -> str:
        return f"<Response {self.status} {self.reason!r} {self.body[:200]!r}>"


class Conn:
    """One TCP connection to 127.0.0.1:``port`` with a socket timeout on every operation."""

    def __init__(self, port: int, timeout: float = 30.0, rcvbuf: int | None = None, sndbuf: int | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        for option, size in ((socket.SO_RCVBUF, rcvbuf), (socket.SO_SNDBUF, sndbuf)):
            if size is not None:  # before connecting: the window is agreed on then
                self.sock.setsockopt(socket.SOL_SOCKET, option, size)
        self.sock.settimeout(timeout)
        self.sock.connect(("127.0.0.1", port))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = bytearray()
        self.eof = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self.sock.close()

    def settimeout(self, seconds: float) -> None:
        self.sock.settimeout(seconds)

    def send(self, data: bytes) -> bool:
        """Send all of ``data``; False when the server has closed or reset the connection."""
        try:
            self.sock.sendall(data)
            return True
        except (BrokenPipeError, ConnectionResetError):
            return False

    def shutdown_write(self) -> None:
        """Half-close: the server reads the end of the stream (a body cut short)."""
        self.sock.shutdown(socket.SHUT_WR)

    # -- reading --------------------------------------------------------------------
    def _fill(self) -> bool:
        if self.eof:
            return False
        try:
            data = self.sock.recv(1 << 16)
        except ConnectionResetError:
            data = b""
        if not data:
            self.eof = True
            return False
        self.buf += data
        return True

    def _line(self, limit: int = HEAD_LIMIT) -> bytes:
        while (end := self.buf.find(b"\r\n")) < 0:
            if len(self.buf) > limit:
                raise ValueError(f"no line end in {len(self.buf)} bytes: {bytes(self.buf[:80])!r}")
            if not self._fill():
                raise Closed(f"closed in a line: {bytes(self.buf[:200])!r}")
        line = bytes(self.buf[:end])
        del self.buf[:end + 2]
        return line

    def _exactly(self, n: int) -> bytes:
        while len(self.buf) < n:
            if not self._fill():
                raise Closed(f"closed after {len(self.buf)} of {n} body bytes")
        data = bytes(self.buf[:n])
        del self.buf[:n]
        return data

    def _to_end(self) -> bytes:
        while self._fill():
            pass
        data = bytes(self.buf)
        self.buf.clear()
        return data

    def _chunked(self) -> bytes:
        parts = []
        while True:
            size = int(self._line().split(b";")[0].strip(), 16)
            if size == 0:
                while self._line():  # trailer fields, up to the empty line
                    pass
                return b"".join(parts)
            parts.append(self._exactly(size))
            if self._line():
                raise ValueError("chunk data not followed by CRLF")

    def response(self, head_only: bool = False) -> Response:
        """The next final response (interim 1xx ones skipped); :class:`Closed` when the
        connection ends first. ``head_only``: a response to HEAD (no body)."""
        while True:
            start = self._line()
            version, _, rest = start.decode("latin-1").partition(" ")
            code, _, reason = rest.partition(" ")
            if not version.startswith("HTTP/1.") or not code.isdigit():
                raise ValueError(f"not a status line: {start[:200]!r}")
            headers, size = [], len(start)
            while line := self._line():
                size += len(line)
                if size > HEAD_LIMIT:
                    raise ValueError("response head over the client's limit")
                name, _, value = line.decode("latin-1").partition(":")
                headers.append((name.strip(), value.strip()))
            status = int(code)
            if 100 <= status < 200:
                continue
            r = Response(status, reason, headers, b"")
            if head_only or status in (204, 304):
                return r
            codings = [c.strip().lower() for v in r.all("transfer-encoding") for c in v.split(",")]
            if codings:
                r.body = self._chunked() if codings[-1] == "chunked" else self._to_end()
            elif (length := r.header("content-length")) is not None:
                r.body = self._exactly(int(length))
            else:
                r.body = self._to_end()
            return r

    def responses(self) -> list[Response]:
        """Every response until the connection closes (bounded by the socket timeout)."""
        out = []
        while True:
            try:
                out.append(self.response())
            except Closed as e:
                if self.buf.strip():
                    raise ValueError(f"{e}; then the connection closed") from None
                return out

    def closed(self) -> bool:
        """Read and drop what comes until the server closes the connection: True when it
        does, :class:`TimeoutError` when it does not within the socket timeout."""
        self._to_end()
        return True

    def unread(self) -> bytes:
        return bytes(self.buf)


def request(method: str, path: str, body: bytes = b"", content_type: str | None = None,
            headers: dict | list | None = None, length: bool = True) -> bytes:
    """The bytes of one HTTP/1.1 request: ``Host``, the fields given (in order; a list
    may repeat a name), ``Content-Type`` and, unless ``length`` is False or the fields give
    one, the body's ``Content-Length``."""
    fields = list(headers.items()) if isinstance(headers, dict) else list(headers or [])
    names = {k.lower() for k, _ in fields}
    if content_type is not None:
        fields.append(("Content-Type", content_type))
    if length and "content-length" not in names and "transfer-encoding" not in names and (body or method == "POST"):
        fields.append(("Content-Length", str(len(body))))
    head = f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n" + "".join(f"{k}: {v}\r\n" for k, v in fields)
    return head.encode("latin-1") + b"\r\n" + body


def chunked(*pieces: bytes) -> bytes:
    """``pieces`` as chunks (RFC 9112, 7.1), then the last chunk and an empty trailer."""
    return b"".join(b"%x\r\n%s\r\n" % (len(p), p) for p in pieces if p) + b"0\r\n\r\n"


OCTET = "application/octet-stream"
JSON = "application/json"


def rows_bytes(wi, wo) -> bytes:
    """Query rows ``wi.xyz, wo.xyz`` (or ``wo.xyz, u``) as little-endian float32."""
    wi, wo = np.broadcast_arrays(np.atleast_2d(wi), np.atleast_2d(wo))
    return np.hstack([wi, wo]).astype("<f4").tobytes()


def query(material: str, op: str, body: bytes, content_type: str = OCTET, headers=None) -> bytes:
    return request("POST", f"/v1/materials/{material}/{op}", body, content_type, headers)


def json_query(material: str, op: str, doc) -> bytes:
    return query(material, op, json.dumps(doc).encode(), JSON)


def multipart(fields: dict, boundary: str = "hostileboundary7d3f") -> tuple[bytes, str]:
    """A multipart/form-data body of ``fields`` (a value is text, or ``(filename, bytes)``
    for a file) and its Content-Type."""
    out = b""
    for name, value in fields.items():
        if isinstance(value, tuple):
            filename, data = value
            out += (f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"; filename="{filename}"\r\n'
                    f"Content-Type: application/octet-stream\r\n\r\n").encode() + data + b"\r\n"
        else:
            out += f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n{value}\r\n'.encode()
    return out + f"--{boundary}--\r\n".encode(), f"multipart/form-data; boundary={boundary}"


def upload(token: str, material_id: str, filename: str, data: bytes) -> bytes:
    body, content_type = multipart({"id": material_id, "file": (filename, data)})
    return request("POST", "/v1/materials", body, content_type, {"Authorization": f"Bearer {token}"})


# -- crafted material files ---------------------------------------------------------------

EXR_MAGIC = b"\x76\x2f\x31\x01"


def _attr(name: str, kind: str, value: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value


def exr_file(width: int, height: int, channels, chunk: bytes = b"", compression: int = 0,
             lines_per_chunk: int = 1) -> bytes:
    """A single-part scanline OpenEXR file of FLOAT ``channels`` written from the file
    layout (openexr.com, "OpenEXR File Layout"): header, offset table, and every chunk the
    same ``chunk`` (so the file stays small whatever its header declares)."""
    chlist = b"".join(c.encode() + b"\0" + struct.pack("<iB3xii", 2, 0, 1, 1) for c in channels) + b"\0"
    box = struct.pack("<4i", 0, 0, width - 1, height - 1)
    header = (EXR_MAGIC + struct.pack("<I", 2)
              + _attr("channels", "chlist", chlist) + _attr("compression", "compression", bytes([compression]))
              + _attr("dataWindow", "box2i", box) + _attr("displayWindow", "box2i", box)
              + _attr("lineOrder", "lineOrder", b"\0") + _attr("pixelAspectRatio", "float", struct.pack("<f", 1))
              + _attr("screenWindowCenter", "v2f", struct.pack("<2f", 0, 0))
              + _attr("screenWindowWidth", "float", struct.pack("<f", 1)) + b"\0")
    n = -(-height // lines_per_chunk)
    if n > 1 << 16:  # the offset table alone would be large: declare it, send none of it
        return header + struct.pack("<Q", len(header) + 8 * n)
    body_at = len(header) + 8 * n
    return header + struct.pack(f"<{n}Q", *[body_at] * n) + struct.pack("<ii", 0, len(chunk)) + chunk


def exr_zip_bomb() -> bytes:
    """About 25 KiB declaring 2048 x 3413 x 3 FLOAT (80 MiB) in ZIP chunks of 16 scanlines,
    every one of them the same compressed zeros."""
    width = 2048
    chunk = zlib.compress(bytes(16 * width * 12), 9).ljust(23 * 1024, b"\0")
    return exr_file(width, 3413, ["B", "G", "R"], chunk, compression=3, lines_per_chunk=16)


def merl_file(dims, values: bytes) -> bytes:
    """A MERL ``.binary``: three int32 dimensions, then float64 values."""
    return struct.pack("<3i", *dims) + values


def loop_body():
    """The body of an ONNX Loop that adds 1 to a scalar each iteration (``onnx.helper``)."""
    from onnx import TensorProto, helper, numpy_helper

    body = helper.make_graph(
        [helper.make_node("Identity", ["cond_in"], ["cond_out"]), helper.make_node("Add", ["v_in", "one"], ["v_out"])],
        "body", [helper.make_tensor_value_info("i", TensorProto.INT64, []),
                 helper.make_tensor_value_info("cond_in", TensorProto.BOOL, []),
                 helper.make_tensor_value_info("v_in", TensorProto.FLOAT, [])],
        [helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
         helper.make_tensor_value_info("v_out", TensorProto.FLOAT, [])],
        initializer=[numpy_helper.from_array(np.array(1, np.float32), "one")])
    return body


def onnx_loop(iterations: int = 1 << 62) -> bytes:
    """An ONNX graph with inputs ``wi``, ``wo`` whose output ``f`` is a Loop of
    ``iterations`` adding 1 to a scalar (built with ``onnx.helper``)."""
    from onnx import TensorProto, helper, numpy_helper

    body = loop_body()
    loop = helper.make_node("Loop", ["M", "cond", "v0"], ["f"], body=body)
    graph = helper.make_graph(
        [loop], "loop", [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["N", 3]) for n in ("wi", "wo")],
        [helper.make_tensor_value_info("f", TensorProto.FLOAT, None)],
        initializer=[numpy_helper.from_array(np.array(iterations, np.int64), "M"),
                     numpy_helper.from_array(np.array(True), "cond"),
                     numpy_helper.from_array(np.array(0, np.float32), "v0")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    model.metadata_props.add(key="channels", value="3")
    return model.SerializeToString()


def onnx_custom_domain() -> bytes:
    """A graph whose one node is an operator of a custom domain."""
    from onnx import TensorProto, helper

    node = helper.make_node("Evil", ["wi", "wo"], ["f"], domain="com.example.hostile")
    graph = helper.make_graph([node], "custom", [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["N", 3])
                                                  for n in ("wi", "wo")],
                              [helper.make_tensor_value_info("f", TensorProto.FLOAT, ["N", 3])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17),
                                                   helper.make_opsetid("com.example.hostile", 1)])
    model.ir_version = 8
    return model.SerializeToString()


# -- processes ----------------------------------------------------------------------------


def rss_bytes(pid: int) -> int:
    """Resident memory of process ``pid`` (``VmRSS`` of ``/proc/<pid>/status``), bytes."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise ValueError(f"no VmRSS for process {pid}")
