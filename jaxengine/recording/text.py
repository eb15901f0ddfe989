"""Delimited text bench files: tab, comma, semicolon or whitespace; decimal comma; header rows.

The delimiter and decimal mark are sniffed from the first data lines. Leading lines that are not
all numbers are header rows (names, then units when a second one is not numeric) or banners;
`#` starts a comment line. The numbers are parsed in one pass of pandas' C parser (a well-kept,
fast tokenizer; numpy's `fromstring` is 5x slower on bench files); when that pass does not give
exactly rows x columns numbers, a line-by-line pass finds the line that is wrong and says so.
"""

import io
import re

import numpy as np

from .compression import read_bytes
from .errors import RecordingError
from .table import Column, Table, split_unit


TEXT_SUFFIXES = (".txt", ".csv", ".tsv", ".dat", ".asc")
"""Suffixes read as delimited text (also below .gz, .bz2, .xz)."""
_HEAD_LINES = 200  # header, banner and comment lines searched before the data
_SNIFF_LINES = 20
_NUMBER = re.compile(rb"^[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf)$", re.I)
_NAMES = {b"\t": "tab", b";": "semicolon", b",": "comma", None: "whitespace"}


def read_text(path: str) -> Table:
    """The columns of a delimited text file (optionally .gz, .bz2 or .xz compressed).

    **Raises:** `RecordingError` naming the file and line: empty, no numeric rows, a row with
    another number of values (the last one: cut off mid-row), a cell that is not a number.

    !!! example
        ```python
        import os, tempfile
        from jaxengine.recording import read_text
        path = os.path.join(tempfile.mkdtemp(), "run.csv")
        with open(path, "w") as f:
            f.write("t [s];p [bar]\\n0,0;1,5\\n0,001;1,75\\n")
        tb = read_text(path)
        [(c.name, c.unit) for c in tb.columns]    # [('t', 's'), ('p', 'bar')]
        tb.columns[1].values                      # [1.5, 1.75]
        ```
    """
    data = _plain(read_bytes(path))
    if not data or data.isspace():  # isspace stops at the first character that is not
        raise RecordingError(path, "is empty", fix="record again or pick another file")
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    head, start, first_line = _split_head(path, data)
    body = data[start:].rstrip()
    sample = [ln for ln in body[:65536].split(b"\n")[:_SNIFF_LINES] if ln.strip()]
    delim, decimal_comma = _sniff(sample)
    widths = [len(_fields(ln, delim)) for ln in sample]
    k = max(set(widths), key=widths.count)
    notes = [f"{_NAMES[delim]}-delimited" + (", decimal comma" if decimal_comma else "")]
    names, units = _header(head, delim, k, notes)
    values = _fast(body, delim, decimal_comma, k)
    lines = None
    if values is None:
        values, lines = _slow(path, body, delim, decimal_comma, k, first_line)
    cols = [
        Column(j, names[j] if names else None, units[j] if units else "", values[:, j].copy())
        for j in range(k)
    ]
    return Table(path, cols, first_line=first_line, lines=lines, notes=notes)


def _plain(data: bytes) -> bytes:
    """ASCII-compatible bytes: UTF-16 (Windows exports) re-encoded, a UTF-8 byte-order mark and
    the quotes some exports put around every number dropped."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        data = data.decode("utf-16").encode()
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b'"' in data[:4096]:
        data = data.replace(b'"', b"")
    return data


def _is_numeric(line: bytes) -> bool:
    toks = [t for t in re.split(rb"[\s;,]+", line) if t]
    return bool(toks) and all(_NUMBER.match(t) for t in toks)


def _split_head(path: str, data: bytes) -> tuple[list[bytes], int, int]:
    """The header lines (comments dropped), the byte offset and 1-based line of the first data
    line: the first numeric line followed by another numeric line (or the end)."""
    head, pos, comment = [], 0, None
    for lineno in range(1, _HEAD_LINES + 1):
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end
        line = data[pos:end].strip()
        if line.startswith(b"#"):
            comment = line.lstrip(b"#").strip()
        elif line:
            if _is_numeric(line):
                if not head and comment:  # np.savetxt and gnuplot put the names in a comment
                    head.append(comment)
                return head, pos, lineno
            head.append(line)
        if end >= len(data):
            break
        pos = end + 1
    if head:
        raise RecordingError(
            path,
            f"no numeric rows in its first {_HEAD_LINES} lines (first line: "
            f"'{head[0][:60].decode(errors='replace')}')",
            fix="is it a text recording? other formats need their suffix (.xlsx, .mf4, .mat)",
        )
    raise RecordingError(path, "holds only comment lines", fix="record again or pick another file")


def _sniff(sample: list[bytes]) -> tuple[bytes | None, bool]:
    """The delimiter (None: runs of whitespace) and whether commas are decimal marks."""
    for d in (b"\t", b";"):
        if all(d in ln for ln in sample):
            return d, any(b"," in ln for ln in sample)
    split = [ln.split() for ln in sample]
    if len({len(f) for f in split}) == 1 and len(split[0]) > 1:
        # "1,25 3,5": whitespace-delimited, commas are decimal marks (one per number at most)
        return None, any(b"," in t for f in split for t in f)
    if any(b"," in ln for ln in sample):
        return b",", False
    return None, False


def _fields(line: bytes, delim: bytes | None) -> list[bytes]:
    if delim is None:
        return line.split()
    f = [t.strip() for t in line.strip().split(delim)]
    return f[:-1] if len(f) > 1 and not f[-1] else f  # a trailing delimiter ends many exports


def _header(head: list[bytes], delim, k: int, notes: list[str]):
    """Names (and units) from the header rows with `k` fields; other lines are banners."""
    rows = [[t.decode(errors="replace") for t in _fields(h, delim)] for h in head]
    fit = [r for r in rows if len(r) == k]
    if len(rows) > len(fit):
        notes.append(f"skipped {len(rows) - len(fit)} banner line(s)")
    if not fit:
        return None, None
    names, units = list(fit[-1]), [""] * k
    if len(fit) >= 2:
        names, units = list(fit[-2]), [u.strip("[]() ") for u in fit[-1]]
    for j, n in enumerate(names):
        names[j], unit = split_unit(n.strip().strip('"'))
        units[j] = units[j].strip().strip('"') or unit
    return names, units


def _fast(body: bytes, delim, decimal_comma: bool, k: int) -> np.ndarray | None:
    """All numbers in one pass of pandas' C parser (5x numpy's `fromstring` on bench files), or
    None when the count, the delimiters or a token do not add up."""
    import pandas  # imported on use: it costs ~1 s of every CLI start, and only import reads text

    if b"#" in body or b"\n\n" in body:
        return None
    n_rows = body.count(b"\n") + 1
    if delim is not None:
        n_delim = body.count(delim)
        if n_delim not in (n_rows * (k - 1), n_rows * k):
            return None
    if delim is not None and n_delim == n_rows * k:  # a delimiter ending every row
        body = body.rstrip(delim).replace(delim + b"\n", b"\n")
    try:
        frame = pandas.read_csv(
            io.BytesIO(body),
            sep=r"\s+" if delim is None else delim.decode(),
            decimal="," if decimal_comma else ".",
            header=None,
            engine="c",
            dtype=np.float64,
            keep_default_na=False,  # "nan" is NaN; an empty field is an error, not a NaN
            na_values=["nan", "NaN", "NAN", "-nan"],
        )
    except (ValueError, pandas.errors.ParserError):
        return None
    values = frame.to_numpy(np.float64)
    if values.shape != (n_rows, k):
        return None
    return values


def _is_float(token: bytes, decimal_comma: bool) -> bool:
    try:
        float(token.replace(b",", b".") if decimal_comma else token)
    except ValueError:
        return False
    return True


def _slow(path: str, body: bytes, delim, decimal_comma: bool, k: int, first_line: int):
    """Line by line: the values and each row's line, or the error of the first wrong line."""
    rows, lines = [], []
    raw_lines = body.split(b"\n")
    last = max((i for i, ln in enumerate(raw_lines) if ln.strip()), default=-1)
    for i, line in enumerate(raw_lines):
        s = line.strip()
        if not s or s.startswith(b"#"):
            continue
        lineno = first_line + i
        f = _fields(s, delim)
        if len(f) != k:
            if i == last and len(f) < k:
                raise RecordingError(
                    path,
                    f"the last row has {len(f)} of {k} values: the file is cut off mid-row",
                    row=lineno,
                    fix="delete that line (the recording stopped while writing) or copy it again",
                )
            raise RecordingError(
                path,
                f"{len(f)} values where the other rows have {k}",
                row=lineno,
                fix="fix or delete that line; every row needs the same columns",
            )
        try:
            rows.append([float(t.replace(b",", b".") if decimal_comma else t) for t in f])
        except ValueError:
            j = next(j for j, t in enumerate(f) if not _is_float(t, decimal_comma))
            cell = f[j].decode(errors="replace")[:40]
            what = "an empty cell" if not cell else f"'{cell}' is not a number"
            raise RecordingError(
                path,
                what,
                row=lineno,
                column=j,
                fix="fix that cell, or delete the line (a comment line starts with #)",
            ) from None
        lines.append(lineno)
    return np.asarray(rows, dtype=np.float64).reshape(-1, k), np.asarray(lines)
