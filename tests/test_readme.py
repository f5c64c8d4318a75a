"""Every code block of README.md runs, as a user would run it.

Which fences run: a ```python block runs in a fresh Python process (this interpreter, code on
stdin); a ```sh block runs in bash with ``-e -o pipefail``; a ```text block is not run (command
grammars, ``make serve`` / ``make test``, Docker). Any other fence fails
:func:`test_every_fence_is_run_or_marked_text`, so no block goes unrun unnoticed.

How: the blocks run in README order, each as its own test, in one temporary working
directory (a later block may read a file an earlier one wrote), against one service this
module starts itself on a free loopback port (:func:`brdf.service.testing.running_server`,
the built-in catalog, a write token in ``BRDF_API_TOKEN`` for the server and the blocks).
The README's address ``http://127.0.0.1:8000`` (what ``make serve`` listens on) is replaced
by that server's; ``brdf`` and ``python`` are this environment's. Each block has a time
limit (:data:`BLOCK_SECONDS`).

Skipped, each with its reason: a sh block that calls ``curl`` where curl is not installed;
``brdf fit`` (and a block reading the file a skipped fit would have written) without
PyTorch (the ``train`` extra).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import pytest

from brdf.service.testing import running_server

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: the address the README's examples use (``make serve``), replaced by the test server's
README_URL = "http://127.0.0.1:8000"
#: fence info strings and whether their blocks run
RUN_KINDS = {"python": True, "sh": True, "text": False}
#: most seconds one block may take: the first use of a kernel compiles it when numba's
#: cache is cold (a fresh clone), which on a loaded 2-core machine has taken minutes
BLOCK_SECONDS = 600
TOKEN = "readme-test-token"

pytestmark = pytest.mark.timeout(BLOCK_SECONDS + 120)


@dataclass(frozen=True)
class Block:
    kind: str  # the fence's info string
    line: int  # README line of the opening fence
    code: str

    @property
    def id(self) -> str:
        return f"{self.kind}-line{self.line}"


def readme_blocks(text: str) -> list[Block]:
    """The fenced code blocks of ``text`` (fences at the start of a line), in order."""
    blocks, kind, start, lines = [], None, 0, []
    for n, line in enumerate(text.splitlines(), 1):
        if kind is None:
            m = re.match(r"```(.*)$", line)
            if m:
                kind, start, lines = m.group(1).strip(), n, []
        elif line.startswith("```"):
            blocks.append(Block(kind, start, "\n".join(lines) + "\n"))
            kind = None
        else:
            lines.append(line)
    assert kind is None, f"README.md line {start}: a fence that is never closed"
    return blocks


BLOCKS = readme_blocks(README.read_text(encoding="utf-8"))
RUNNABLE = [b for b in BLOCKS if RUN_KINDS.get(b.kind)]


def _fit_outputs(blocks) -> set[str]:
    """Files written by the ``brdf fit`` commands of ``blocks`` (their ``-o`` argument)."""
    return {m.group(1) for b in blocks for m in re.finditer(r"brdf fit .*?(?:-o|--out)\s+(\S+)", b.code)}


def test_every_fence_is_run_or_marked_text():
    unknown = [f"line {b.line}: ```{b.kind}" for b in BLOCKS if b.kind not in RUN_KINDS]
    assert not unknown, ("README fences must be python or sh (run by this test) or text (not run): "
                         + ", ".join(unknown))


def test_readme_has_the_examples_it_promises():
    sh = [b for b in RUNNABLE if b.kind == "sh"]
    assert any("curl " in b.code for b in sh), "a curl query"
    assert any("brdf " in b.code for b in sh), "brdf commands"
    own_inputs = [b for b in RUNNABLE if b.kind == "python" and "brdf_client" not in b.code
                  and "np.array(" in b.code]
    assert own_inputs, "a Python snippet that defines its own inputs"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    data = tmp_path_factory.mktemp("brdf-data")
    with running_server(env={"BRDF_API_TOKEN": TOKEN, "BRDF_DATA_DIR": str(data)}, timeout=120) as s:
        yield s


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("readme")


def test_routes_are_in_the_readme(server):
    """Every route the service publishes is named in the README (``{material_id}`` as ``{id}``)."""
    with urllib.request.urlopen(server.url + "/openapi.json", timeout=30) as r:
        paths = json.load(r)["paths"]
    text = README.read_text(encoding="utf-8")
    missing = [p for p in paths if p.replace("{material_id}", "{id}") not in text]
    assert not missing, f"routes not in README.md: {missing}"


def _skip_reason(block: Block) -> str | None:
    earlier = BLOCKS[:BLOCKS.index(block)]
    if block.kind == "sh" and re.search(r"\bcurl\b", block.code) and shutil.which("curl") is None:
        return "curl is not installed"
    no_torch = importlib.util.find_spec("torch") is None
    if no_torch and "brdf fit" in block.code:
        return "brdf fit needs PyTorch (the train extra)"
    if no_torch and any(name in block.code for name in _fit_outputs(earlier)):
        return "reads a file written by brdf fit, which needs PyTorch (the train extra)"
    return None


@pytest.mark.parametrize("block", RUNNABLE, ids=[b.id for b in RUNNABLE])
def test_block_runs(block: Block, server, workdir):
    reason = _skip_reason(block)
    if reason:
        pytest.skip(f"README.md line {block.line}: {reason}")
    code = block.code.replace(README_URL, server.url)
    env = {**os.environ, "BRDF_API_TOKEN": TOKEN, "PYTHONUNBUFFERED": "1",
           "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])}
    argv = [sys.executable, "-"] if block.kind == "python" else ["bash", "-e", "-o", "pipefail", "-s"]
    try:
        r = subprocess.run(argv, input=code, cwd=workdir, env=env, capture_output=True, text=True,
                           timeout=BLOCK_SECONDS)
    except subprocess.TimeoutExpired:
        pytest.fail(f"README.md line {block.line}: {block.kind} block did not finish in {BLOCK_SECONDS} s")
    assert r.returncode == 0, (f"README.md line {block.line}: {block.kind} block exited {r.returncode}\n"
                               f"--- stdout\n{r.stdout[-3000:]}\n--- stderr\n{r.stderr[-3000:]}")
