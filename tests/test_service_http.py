"""The query routes under a real server (granian, one worker): request bodies arrive whole
however they are cut -- one large body, many tiny chunks of a chunked upload, a body
trickled in pieces followed by the next request on the same connection."""

from __future__ import annotations

import http.client
import json
import socket
import time

import numpy as np
import pytest

from brdf.service.testing import running_server

pytestmark = pytest.mark.timeout(300)
ALBEDO = 0.6
#: the service rounds its float64 pdf to float32 once: within one float32 ulp (2^-23
#: relative) of the float64 reference; the bound leaves one more for the float64 arithmetic
RTOL = 2.0**-22
OCTET = {"Content-Type": "application/octet-stream"}


@pytest.fixture(scope="module")
def port(tmp_path_factory):
    catalog = tmp_path_factory.mktemp("http") / "catalog.json"
    catalog.write_text(json.dumps([{"id": "white", "spec": {"model": "lambert", "albedo": ALBEDO}}]))
    with running_server(["--no-builtin", "--catalog", str(catalog)], timeout=240) as server:
        yield int(server.url.rsplit(":", 1)[1])


def rows(rng, n):
    """(n, 6) float32 rows whose wi points below the horizon for every third pair, so
    the answer depends on each row landing where it was sent."""
    w = rng.normal(size=(n, 6))
    w[:, 5] = np.abs(w[:, 5]) + 0.1
    w[:, 2] = np.abs(w[:, 2]) + 0.1
    w[::3, 2] *= -1
    return w.astype("<f4")


def expected_pdf(r):
    """Lambert's pdf, cos theta_i / pi, from the float32 rows (numpy, float64)."""
    wi = r[:, :3].astype(np.float64)
    return np.where(wi[:, 2] > 0, wi[:, 2] / np.linalg.norm(wi, axis=1), 0.0) / np.pi


def answer(conn):
    resp = conn.getresponse()
    data = resp.read()
    assert resp.status == 200, data
    return np.frombuffer(data, "<f4")


def test_a_large_body_arrives_whole(port, rng):
    r = rows(rng, 200_000)  # 4.8 MB: many reads of the socket
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    conn.request("POST", "/v1/materials/white/pdf", body=r.tobytes(), headers=OCTET)
    np.testing.assert_allclose(answer(conn), expected_pdf(r), rtol=RTOL, atol=0)
    conn.request("POST", "/v1/materials/white/eval_pdf", body=r.tobytes(), headers=OCTET)  # kept alive
    got = answer(conn).reshape(-1, 4)
    lit = r[:, 2] > 0
    np.testing.assert_allclose(got[lit, :3], np.float32(ALBEDO / np.pi), rtol=RTOL, atol=0)
    assert np.all(got[~lit] == 0)
    np.testing.assert_allclose(got[:, 3], expected_pdf(r), rtol=RTOL, atol=0)
    conn.close()


def test_many_tiny_chunks_of_a_chunked_upload_arrive_whole(port, rng):
    r = rows(rng, 3000)
    raw = r.tobytes()
    pieces = [raw[i:i + 7] for i in range(0, len(raw), 7)]  # 7-byte chunks: rows cut anywhere
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    conn.request("POST", "/v1/materials/white/pdf", body=iter(pieces), encode_chunked=True,
                 headers={**OCTET, "Transfer-Encoding": "chunked"})
    np.testing.assert_allclose(answer(conn), expected_pdf(r), rtol=RTOL, atol=0)
    conn.close()


def test_a_body_trickled_in_pieces_then_the_next_request_on_the_connection(port, rng):
    r1, r2 = rows(rng, 500), rows(rng, 40)
    raw = r1.tobytes()
    with socket.create_connection(("127.0.0.1", port), timeout=120) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        head = (f"POST /v1/materials/white/pdf HTTP/1.1\r\nHost: x\r\nContent-Type: application/octet-stream\r\n"
                f"Content-Length: {len(raw)}\r\n\r\n").encode()
        s.sendall(head)
        for i in range(0, len(raw), 1001):
            s.sendall(raw[i:i + 1001])
            time.sleep(0.002)
        raw2 = r2.tobytes()
        s.sendall(head.replace(str(len(raw)).encode(), str(len(raw2)).encode()) + raw2)  # kept alive
        f = s.makefile("rb")
        for r in (r1, r2):
            status = f.readline()
            assert b" 200 " in status, status
            length = None
            while (line := f.readline()) not in (b"\r\n", b""):
                name, _, value = line.decode().partition(":")
                if name.lower() == "content-length":
                    length = int(value)
            got = np.frombuffer(f.read(length), "<f4")
            np.testing.assert_allclose(got, expected_pdf(r), rtol=RTOL, atol=0)
