"""Every documented example runs: the ```python blocks of README.md and docs/**/*.md, and those of
the library's docstrings (the `!!! example` blocks of jaxengine/, estimators/, fit/).

One test per block, named `file:line` (the line of its opening fence). The blocks of one document
(a Markdown file, or all docstrings of one module) share one namespace and run in order, the way a
reader runs them: a test first runs the earlier blocks of its document that have not run yet.
Every document starts from the namespace `SETUP` (the imports the docs take for granted) in a
temporary directory of its own holding `FILES` (a small dataset as `run.h5`), so examples that
read a file find one and examples that write files leave nothing behind.

Slow blocks (above ~10 s on a 2-core CPU: a first compile of the simulator or a fit) are marked
`slow` and run with `pytest -m slow`. A block is slow when
- its text holds one of the `SLOW` pieces below (`je.simulate(`, `je.maps.run(`, the fits, ...),
- or, in Markdown, the line above its fence is the comment `<!-- slow -->` (invisible in the
  rendered page),
- or it uses a name that only an earlier slow block of its document defines: a fast block never
  depends on a slow one, so the default run does not run slow blocks for it.
`<!-- no-run -->` above a Markdown fence keeps a block that is not meant to run out of the suite.
"""

import ast
import builtins
import importlib.util
import io
import re
import shutil
import textwrap
import tokenize
from dataclasses import dataclass, field
from pathlib import Path

import jax
import matplotlib
import pytest


matplotlib.use("Agg")  # examples that plot must not need a display

ROOT = Path(__file__).resolve().parents[1]
MARKDOWN = ["README.md", "docs/**/*.md"]
PACKAGES = ["jaxengine", "estimators", "fit"]

SETUP = """
import jax, jax.numpy as jnp, numpy as np
import jaxengine as je, estimators, estimators as es, fit
"""
# every document's working directory holds these: {name: file in the repository}
FILES = {"run.h5": "tests/data/v0_1/dataset_si1cyl.h5"}  # 1 point, 2 cycles of si-1cyl

# pieces of text that make a block slow (each is a compile of tens of seconds on 2 cores)
SLOW = (
    "simulate(",
    "simulate_batch(",
    "simulate_schedule(",
    "maps.run(",
    "iterate_batches(",
    "DatasetWriter(",
    "solve_target",
    "identify_crank(",
    "identify_wiebe(",
    "identify(",
    "observe_batch(",
    "refine_record(",
    "simulated_batches(",
    "jaxengine simulate",
    "simulate_closed_loop(",
    "calibrate_spark_map(",
    "tune_pi(",
    "run_transients(",
    "jaxengine control",
    "run_on_ray(",
    "twin_records(",
    "simulate_points(",
)

FENCE = re.compile(
    r"^(?P<indent>[ \t]*)(?P<fence>```+)[ \t]*python[ \t]*\n"
    r"(?P<body>.*?)^(?P=indent)(?P=fence)[ \t]*$",
    re.MULTILINE | re.DOTALL,
)
MARK = re.compile(r"<!--\s*(slow|no-run)\b[^>]*-->\s*$")


@dataclass
class Block:
    path: str  # relative to the repository root
    line: int  # 1-based line of the opening fence in the file
    source: str  # dedented code
    slow: bool = False


@dataclass
class Document:
    path: str
    blocks: list[Block] = field(default_factory=list)
    namespace: dict | None = None
    done: set[int] = field(default_factory=set)
    workdir: Path | None = None
    x64: bool | None = None  # the float64 setting its blocks left (None: the process's)


def _without_comments(source: str) -> str:
    """The code of a block without its comments (`# or je.simulate(...)` is not a call)."""
    try:
        tokens = tokenize.generate_tokens(io.StringIO(source).readline)
        return tokenize.untokenize(t for t in tokens if t.type != tokenize.COMMENT)
    except (tokenize.TokenError, SyntaxError):
        return source


def _blocks_in_text(path: str, text: str, first_line: int, markdown: bool):
    """The python fences of `text`, which starts on line `first_line` of the file."""
    for m in FENCE.finditer(text):
        line = first_line + text.count("\n", 0, m.start())
        before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        mark = MARK.search(before) if markdown else None
        if mark and mark.group(1) == "no-run":
            continue
        source = textwrap.dedent(m.group("body"))
        code = _without_comments(source)
        slow = bool(mark) or any(piece in code for piece in SLOW)
        yield Block(path, line, source, slow)


def _names(source: str):
    """(names the block binds, names it reads) at its top level and inside it."""
    bound, read = set(), set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Name):
            (read if isinstance(node.ctx, ast.Load) else bound).add(node.id)
        elif isinstance(node, ast.alias):
            bound.add((node.asname or node.name).split(".")[0])
        elif isinstance(node, ast.FunctionDef | ast.ClassDef):
            bound.add(node.name)
        elif isinstance(node, ast.arg):
            bound.add(node.arg)
    return bound, read


def _propagate_slow(blocks: list[Block]) -> None:
    """Mark slow every block that reads a name only earlier slow blocks bind."""
    fast = set(dir(builtins)) | _names(SETUP)[0]
    slow_only = set()
    for b in blocks:
        try:
            bound, read = _names(b.source)
        except SyntaxError:
            continue  # its own test reports it
        if not b.slow and (read - bound) & slow_only:
            b.slow = True
        if b.slow:
            slow_only |= bound - fast
        else:
            fast |= bound
            slow_only -= bound


def _docstrings(source: str):
    """(first line, text) of every module, class and function docstring."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                if isinstance(body[0].value.value, str):
                    yield body[0].value.lineno, body[0].value.value


def collect_documents() -> list[Document]:
    docs = []
    for pattern in MARKDOWN:
        for file in sorted(ROOT.glob(pattern)):
            rel = file.relative_to(ROOT).as_posix()
            docs.append(Document(rel, list(_blocks_in_text(rel, file.read_text(), 1, True))))
    for package in PACKAGES:
        for file in sorted((ROOT / package).rglob("*.py")):
            rel = file.relative_to(ROOT).as_posix()
            blocks = []
            for lineno, text in _docstrings(file.read_text()):
                blocks.extend(_blocks_in_text(rel, text, lineno, False))
            docs.append(Document(rel, sorted(blocks, key=lambda b: b.line)))
    for doc in docs:
        _propagate_slow(doc.blocks)
    return [d for d in docs if d.blocks]


DOCUMENTS = collect_documents()
CASES = [
    pytest.param(doc, i, id=f"{b.path}:{b.line}", marks=[pytest.mark.slow] if b.slow else [])
    for doc in DOCUMENTS
    for i, b in enumerate(doc.blocks)
]


def _run(block: Block, namespace: dict) -> None:
    # pad with newlines so that tracebacks name the block's real line in the file
    code = compile("\n" * (block.line) + block.source, str(ROOT / block.path), "exec")
    exec(code, namespace)


@pytest.mark.parametrize("doc, index", CASES)
def test_example_runs(doc: Document, index: int, tmp_path_factory, monkeypatch):
    run_in_document(doc, index, tmp_path_factory, monkeypatch)


# modules of the `cluster` extra: a block that names one is skipped where it is not installed
# (the README's `.[test]` set-up), as the cluster tests skip (`pytest.importorskip`)
OPTIONAL = ("zarr", "xarray", "ray")


def run_in_document(doc: Document, index: int, tmp_path_factory, monkeypatch) -> None:
    """Run block `index` of `doc` in the document's namespace and directory."""
    for name in OPTIONAL:
        if re.search(rf"\b{name}\b", doc.blocks[index].source) and not importlib.util.find_spec(
            name
        ):
            pytest.skip(f"needs {name}: pip install -e '.[cluster]'")
    if doc.namespace is None:
        doc.workdir = tmp_path_factory.mktemp(re.sub(r"\W", "_", doc.path))
        for name, source in FILES.items():
            shutil.copyfile(ROOT / source, doc.workdir / name)
        doc.namespace = {"__name__": f"example:{doc.path}"}
        exec(SETUP, doc.namespace)
    monkeypatch.chdir(doc.workdir)
    # a document may switch float64 on or off (`jax.config.update("jax_enable_x64", ...)`): that
    # holds for its later blocks, not for the rest of the test process
    process_x64 = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", process_x64 if doc.x64 is None else doc.x64)
    try:
        for i in range(index):  # earlier blocks this run did not reach (e.g. -k), fast ones only
            if i not in doc.done and not doc.blocks[i].slow:
                doc.done.add(i)
                try:
                    _run(doc.blocks[i], doc.namespace)
                except Exception:
                    pass  # its own test reports it
        doc.done.add(index)
        _run(doc.blocks[index], doc.namespace)
    finally:
        doc.x64 = jax.config.jax_enable_x64
        jax.config.update("jax_enable_x64", process_x64)


def test_examples_are_collected():
    """The collector finds the docstring examples (a pattern that silently matched nothing would
    make every other test here vacuous), and the slow rule sees through a dependency."""
    assert "jaxengine/physics/kinematics.py" in {d.path for d in DOCUMENTS}
    assert sum(len(d.blocks) for d in DOCUMENTS if not d.path.endswith(".md")) >= 80
    blocks = [
        Block("x.md", 1, "res = je.simulate(spec, op)\n", True),
        Block("x.md", 5, "import numpy as np\nx = np.asarray(res.omega)\n"),
        Block("x.md", 9, "y = np.ones(3)\n"),
    ]
    _propagate_slow(blocks)
    assert [b.slow for b in blocks] == [True, True, False]


def test_a_document_keeps_its_float64_setting_to_itself(tmp_path_factory, monkeypatch):
    before = jax.config.jax_enable_x64
    flip = not before
    doc = Document(
        "x.md",
        [
            Block("x.md", 1, f"jax.config.update('jax_enable_x64', {flip})\n"),
            Block("x.md", 3, f"assert jax.config.jax_enable_x64 == {flip}\n"),
        ],
    )
    for i in range(2):
        run_in_document(doc, i, tmp_path_factory, monkeypatch)
        assert jax.config.jax_enable_x64 == before
