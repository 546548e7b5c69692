"""File I/O for the psr commands: reading .POMDP files and action-observation CSVs, and
writing CSVs all-or-nothing (sessions.files.atomic_file).

Sequences are read in a compact form. The common layout (every symbol one character, every
row ``a,o`` and a newline) is read as bytes and decoded at once; any other file is parsed in
blocks by pyarrow's reader and every block is turned into small integer codes at once, so
memory is about two bytes a step plus one block, whatever the file's size. A file the fast
readers find anything odd in (ragged rows, an empty cell, an unknown symbol, a bad header)
is read again line by line only to name the first bad line. Per-step predictions are
written as text built by array operations (:func:`write_predictions`). Outputs are checked before any work: the folder exists and
is writable, and no output is one of the inputs (also through symbolic links or another
relative spelling).
"""

from __future__ import annotations

import array
import csv
import io
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from app.csv_text import prediction_rows
from app.errors import CommandError
from psr.pomdp import POMDP, parse_pomdp
from psr.sequences import Alphabet
from sessions.files import atomic_file

SEQUENCE_HEADER = ("action", "observation")
MAX_SYMBOLS = 256  # distinct actions or observations a sequence may use
MAX_POMDP_FILE_BYTES = 256 * 2**20  # larger .POMDP texts are refused before reading
_BLOCK = 1 << 22  # [bytes] parsed at once


def _short(text: str, limit: int = 40) -> str:
    """A symbol or cell for an error message, cut to ``limit`` characters."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"... ({len(text):,} characters)"


def _existing_file(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise CommandError(f"{path}: no such file")
    return path


def read_pomdp(path: str | Path) -> POMDP:
    """Read a Cassandra .POMDP file; errors name the file (and line)."""
    path = _existing_file(path)
    size = path.stat().st_size
    if size > MAX_POMDP_FILE_BYTES:
        raise CommandError(f"{path}: {size / 2**20:,.0f} MiB is larger than the {MAX_POMDP_FILE_BYTES // 2**20} MiB "
                           "a .POMDP file may have")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise CommandError(f"{path}: cannot read: {error}") from None
    return parse_pomdp(text, str(path))


def _sorted_symbols(symbols: Iterable[str]) -> tuple[str, ...]:
    unique = set(symbols)
    if all(s.lstrip("-").isdigit() for s in unique):
        return tuple(sorted(unique, key=int))
    return tuple(sorted(unique))


def read_sequence(path: str | Path, alphabet: Alphabet | None = None) -> tuple[np.ndarray, np.ndarray, Alphabet]:
    """Read a CSV with header ``action,observation``; returns (actions, observations, alphabet),
    the codes as small integer arrays.

    With ``alphabet`` every symbol must be one of its names; without, the alphabet is the
    sorted set of symbols in the file (cells are stripped of surrounding spaces; blank rows
    are skipped).
    """
    path = _existing_file(path)
    result = _read_characters(path, alphabet)
    if result is None:
        try:
            result = _read_fast(path, alphabet)
        except _Irregular:
            result = None
    if result is None:  # the line-by-line reader names the first bad line, or reads what the fast one would not
        result = _read_slow(path, alphabet)
    return result


class _Irregular(Exception):
    """The fast reader met something it leaves to the line-by-line reader to describe."""


_CHARACTERS_LIMIT = 256 * 2**20  # [bytes] files larger than this are read in blocks (memory)
_PLAIN = np.zeros(256, dtype=bool)  # bytes that may be a one-character symbol: printable, no space, comma or quote
_PLAIN[0x21:0x7F] = True
_PLAIN[[ord(","), ord('"')]] = False


def _read_characters(path: Path, alphabet: Alphabet | None) -> tuple[np.ndarray, np.ndarray, Alphabet] | None:
    """Read a file whose rows are all ``a,o`` with one-character symbols (newline or CRLF), in
    a few array operations; None for any other file (the other readers take it)."""
    try:
        if path.stat().st_size > _CHARACTERS_LIMIT:
            return None
        data = path.read_bytes()
    except OSError:
        return None
    first = data.find(b"\n")
    crlf = first > 0 and data[first - 1 : first] == b"\r"
    if data[: first - crlf] != b"action,observation":
        return None
    if not data.endswith(b"\n"):
        data += b"\r\n" if crlf else b"\n"
    width = 5 if crlf else 4
    body = len(data) - first - 1
    if body == 0 or body % width:
        return None
    rows = np.frombuffer(data, dtype=np.uint8, offset=first + 1).reshape(-1, width)  # (steps, width)
    if not (np.all(rows[:, 1] == ord(",")) and np.all(rows[:, -1] == ord("\n")) and (not crlf or np.all(rows[:, 3] == ord("\r")))):
        return None
    columns = []
    for column, names in ((rows[:, 0], alphabet.actions if alphabet else None),
                          (rows[:, 2], alphabet.observations if alphabet else None)):
        present = np.flatnonzero(np.bincount(column, minlength=256))
        if not np.all(_PLAIN[present]):
            return None
        symbols = [chr(byte) for byte in present.tolist()]
        if names is not None and any(symbol not in names for symbol in symbols):
            return None  # the line-by-line reader names the first unknown symbol
        columns.append((column, present, symbols))
    if alphabet is None:
        alphabet = Alphabet(_sorted_symbols(columns[0][2]), _sorted_symbols(columns[1][2]))
    codes = []
    for (column, present, symbols), names in zip(columns, (alphabet.actions, alphabet.observations)):
        table = np.zeros(256, dtype=np.int8 if len(names) < 128 else np.int16)
        table[present] = [names.index(symbol) for symbol in symbols]
        codes.append(table[column])
    return codes[0], codes[1], alphabet


def _read_fast(path: Path, alphabet: Alphabet | None) -> tuple[np.ndarray, np.ndarray, Alphabet]:
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    try:
        reader = pa_csv.open_csv(
            str(path), read_options=pa_csv.ReadOptions(block_size=_BLOCK),
            parse_options=pa_csv.ParseOptions(newlines_in_values=False),
            convert_options=pa_csv.ConvertOptions(column_types={name: pa.string() for name in SEQUENCE_HEADER}))
    except (pa.ArrowInvalid, pa.ArrowException, OSError, UnicodeDecodeError):
        raise _Irregular from None
    names = [name.strip() for name in reader.schema.names]
    if tuple(names) != SEQUENCE_HEADER:
        raise _Irregular
    blocks: list[tuple[np.ndarray, list[str], np.ndarray, list[str]]] = []
    try:
        for batch in reader:
            columns = []
            for column in (batch.column(0), batch.column(1)):
                if column.null_count:
                    raise _Irregular
                encoded = column.dictionary_encode()
                symbols = [s.strip() for s in encoded.dictionary.to_pylist()]
                if len(symbols) > MAX_SYMBOLS or any(len(s) > 200 for s in symbols):
                    raise _Irregular
                columns.append((encoded.indices.to_numpy(zero_copy_only=False).astype(np.int16), symbols))
            (a_codes, a_symbols), (o_codes, o_symbols) = columns
            blocks.append((a_codes, a_symbols, o_codes, o_symbols))
    except (pa.ArrowInvalid, pa.ArrowException, UnicodeDecodeError):
        raise _Irregular from None
    if alphabet is None:
        a_all = {s for block in blocks for s in block[1]}
        o_all = {s for block in blocks for s in block[3]}
        if "" in a_all or "" in o_all or len(a_all) > MAX_SYMBOLS or len(o_all) > MAX_SYMBOLS:
            raise _Irregular
        alphabet = Alphabet(_sorted_symbols(a_all), _sorted_symbols(o_all))
    action_index = {name: i for i, name in enumerate(alphabet.actions)}
    observation_index = {name: i for i, name in enumerate(alphabet.observations)}
    actions, observations = [], []
    for a_codes, a_symbols, o_codes, o_symbols in blocks:
        try:
            a_map = np.array([action_index[s] for s in a_symbols], dtype=np.int8 if len(action_index) < 128 else np.int16)
            o_map = np.array([observation_index[s] for s in o_symbols],
                             dtype=np.int8 if len(observation_index) < 128 else np.int16)
        except KeyError:
            raise _Irregular from None
        actions.append(a_map[a_codes] if a_codes.size else a_map[:0])
        observations.append(o_map[o_codes] if o_codes.size else o_map[:0])
    if not actions or sum(len(a) for a in actions) == 0:
        raise _Irregular
    return np.concatenate(actions), np.concatenate(observations), alphabet


def _read_slow(path: Path, alphabet: Alphabet | None) -> tuple[np.ndarray, np.ndarray, Alphabet]:
    """Read line by line (codes kept as 2-byte integers); raise the error of the first bad line."""
    csv.field_size_limit(2**31 - 1)
    try:
        with path.open(newline="", encoding="utf-8") as stream:
            rows = csv.reader(stream)
            header = next(rows, None)
            if header is None or tuple(cell.strip() for cell in header) != SEQUENCE_HEADER:
                found = ",".join(header) if header else "an empty file"
                raise CommandError(f"{path}:1: expected the header 'action,observation', found {_short(found)}")
            seen_a: dict[str, int] = {}
            seen_o: dict[str, int] = {}
            codes_a, codes_o = array.array("h"), array.array("h")
            steps = 0
            for number, row in enumerate(rows, start=2):
                if not row or all(not cell.strip() for cell in row):
                    continue
                if len(row) != 2:
                    raise CommandError(f"{path}:{number}: expected 2 fields (action,observation), found {len(row)}")
                action, observation = row[0].strip(), row[1].strip()
                for kind, value, names, seen in (("action", action, alphabet.actions if alphabet else None, seen_a),
                                                 ("observation", observation,
                                                  alphabet.observations if alphabet else None, seen_o)):
                    if not value:
                        raise CommandError(f"{path}:{number}: empty {kind}")
                    if len(value) > 200:
                        raise CommandError(f"{path}:{number}: {kind} {_short(value)} is longer than 200 characters")
                    if names is not None and value not in names:
                        raise CommandError(f"{path}:{number}: unknown {kind} {_short(value)}; known: "
                                           f"{', '.join(names)}")
                    seen.setdefault(value, len(seen))
                    if len(seen) > MAX_SYMBOLS:
                        raise CommandError(f"{path}:{number}: more than {MAX_SYMBOLS} distinct {kind}s")
                codes_a.append(seen_a[action])
                codes_o.append(seen_o[observation])
                steps += 1
    except csv.Error as error:
        raise CommandError(f"{path}: not a readable CSV: {error}") from None
    except UnicodeDecodeError as error:
        raise CommandError(f"{path}: not UTF-8 text: {error}") from None
    except OSError as error:
        raise CommandError(f"{path}: cannot read: {error}") from None
    if steps == 0:
        raise CommandError(f"{path}: no steps after the header")
    if alphabet is None:
        alphabet = Alphabet(_sorted_symbols(seen_a), _sorted_symbols(seen_o))
    a_map = np.array([alphabet.actions.index(name) for name in seen_a], dtype=np.int16)
    o_map = np.array([alphabet.observations.index(name) for name in seen_o], dtype=np.int16)
    return (a_map[np.frombuffer(codes_a, dtype=np.int16)], o_map[np.frombuffer(codes_o, dtype=np.int16)], alphabet)


def _same_file(first: Path, second: Path) -> bool:
    try:
        if first.exists() and second.exists():
            return os.path.samefile(first, second)
    except OSError:
        pass
    return os.path.realpath(first) == os.path.realpath(second)


def check_writable(path: str | Path, inputs: Sequence[str | Path | None] = ()) -> Path:
    """The output path, refusing before any work: a missing or unwritable folder, a folder in
    its place, or an output that is one of the ``inputs``."""
    path = Path(path)
    for source in inputs:
        if source is not None and _same_file(path, Path(source)):
            raise CommandError(f"{path}: is also an input ({source}); choose another output file")
    folder = path.parent
    if not folder.exists() or not folder.is_dir():
        raise CommandError(f"{path}: folder {folder} does not exist")
    if path.is_dir():
        raise CommandError(f"{path}: is a folder")
    try:  # a real probe: permission bits do not bind every user, and file systems can be read-only
        handle, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=folder)
        os.close(handle)
        os.unlink(probe)
    except OSError as error:
        raise CommandError(f"{path}: folder {folder} is not writable ({error.strerror})") from None
    return path



def write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence[object]]) -> None:
    """Write a CSV all-or-nothing, as an ordinary file (sessions.files.atomic_file)."""
    path = check_writable(path)
    with atomic_file(path, text=True) as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)


def write_columns(path: str | Path, header: Sequence[str], columns: Sequence[object]) -> None:
    """Write equal-length columns (numpy arrays or pyarrow arrays) as a CSV, all-or-nothing,
    through pyarrow's writer (about a second per 10^6 rows of five columns)."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    path = check_writable(path)
    try:
        table = pa.table(dict(zip(header, columns)))
        with atomic_file(path) as stream:
            stream.write((",".join(header) + "\n").encode("utf-8"))
            pa_csv.write_csv(table, stream, write_options=pa_csv.WriteOptions(include_header=False, quoting_style="none"))
    except pa.ArrowInvalid as error:
        raise CommandError(f"{path}: cannot write: {error}") from None


def write_predictions(path: str | Path, header: Sequence[str], actions: np.ndarray, action_names: Sequence[str],
                      observations: np.ndarray, observation_names: Sequence[str], probabilities: np.ndarray) -> None:
    """Write ``step,action,observation,p...`` rows all-or-nothing, each probability rounded to
    6 decimals and printed in its shortest form (``0.5``, ``0.333208``, ``1``: the text
    :func:`write_columns` gives), built as bytes by array operations. Symbols that need quoting
    or probabilities outside [0, 1] go through :func:`write_columns` / the csv module.  # (N, O)"""
    probabilities = np.asarray(probabilities, dtype=float)
    names = [str(name) for name in list(action_names) + list(observation_names)]
    plain = not any(set(name) & set(',"\r\n') for name in names)
    if not (plain and len(actions) and np.all((probabilities >= 0.0) & (probabilities <= 1.0))):
        columns = [np.arange(len(actions)), symbol_column(actions, action_names), symbol_column(observations, observation_names)]
        columns += [np.round(probabilities[:, j], 6) for j in range(probabilities.shape[1])]
        try:
            write_columns(path, header, columns)
        except CommandError:  # symbols that need quoting: the plain writer
            rows = ([t, action_names[a], observation_names[o]] + [f"{p:.6g}" for p in probabilities[t]]
                    for t, (a, o) in enumerate(zip(actions.tolist(), observations.tolist())))
            write_csv(path, header, rows)
        return
    path = check_writable(path)
    with atomic_file(path) as stream:
        stream.write((",".join(header) + "\n").encode("utf-8"))
        for chunk in prediction_rows(actions, action_names, observations, observation_names, probabilities):
            stream.write(chunk)


def write_sequence_chunks(path: str | Path, actions: Sequence[str], observations: Sequence[str],
                          chunks: Iterable[tuple[np.ndarray, np.ndarray]]) -> None:
    """Write ``action,observation`` rows from pieces of codes, all-or-nothing (memory: one piece)."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    path = check_writable(path)
    plain = any(set(name) & set(',"\r\n') for name in list(actions) + list(observations))
    with atomic_file(path) as stream:
        stream.write(b"action,observation\n")
        for a, o in chunks:
            if plain:  # names that need quoting: the csv module
                text = io.StringIO()
                csv.writer(text, lineterminator="\n").writerows(zip((actions[i] for i in a.tolist()),
                                                                      (observations[i] for i in o.tolist())))
                stream.write(text.getvalue().encode("utf-8"))
                continue
            table = pa.table({"action": symbol_column(a, actions), "observation": symbol_column(o, observations)})
            pa_csv.write_csv(table, stream, write_options=pa_csv.WriteOptions(include_header=False,
                                                                              quoting_style="none"))


def symbol_column(codes: np.ndarray, names: Sequence[str]):
    """A pyarrow string column of ``names[code]`` (fast: a dictionary array, then a cast)."""
    import pyarrow as pa

    return pa.DictionaryArray.from_arrays(pa.array(np.asarray(codes, dtype=np.int32)), pa.array(list(names))).cast(pa.string())
