"""Per-item records (a manifest's `items` and `inputs`) as a parquet table, by column.

A manifest of 800K objects held its per-item records as JSON: 569 bytes an object, 455 MB,
27 s to write and 9 s to read, loaded whole by every stage that only wanted the header. The
records go instead into a parquet file beside manifest.json (zstd; typed columns), as
Objaverse-XL's and LeRobot's per-item metadata do, and the manifest keeps the file's name, row
count and sha256.

Columns: one per key, in first-seen order. A key whose values are all one scalar type (str,
int, float, bool) or all lists of one scalar type is stored typed; anything else (a dict, mixed
types, nested lists, empty lists only) as the JSON text of each value, named in the file's
`mvpdata.json_columns` metadata. A record reads back as the dict it was: a key every record
has keeps its None values (null in the column, the column named in `mvpdata.full_columns`); in
any other column a null is a key the record lacks, and where records both lack a key and hold it
as None, the column is JSON text (the text "null" is None, a null is absent).
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

#: rows a parquet row group holds: a reader of a few rows decodes one group, not the file
ROW_GROUP = 65536
_JSON_KEY = b"mvpdata.json_columns"
_FULL_KEY = b"mvpdata.full_columns"
_SCALARS = (str, int, float, bool)


def _kind(values: list) -> str:
    """'scalar', 'list' or 'json' for one column's non-null values."""
    types = {type(v) for v in values}
    if len(types) == 1 and types <= set(_SCALARS):
        return "scalar"
    if types == {list}:
        inner = {type(x) for v in values for x in v}
        if len(inner) == 1 and inner <= set(_SCALARS):
            return "list"
    return "json"


def to_parquet(records: list[dict], *, row_group: int = ROW_GROUP) -> bytes:
    """The parquet bytes of a list of flat-ish dicts (see the module's column rules)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    keys: dict[str, None] = {}
    for r in records:
        keys.update(dict.fromkeys(r))
    columns, json_cols, full_cols = {}, [], []
    for k in keys:
        col = [r.get(k) for r in records]
        has = [k in r for r in records]
        full = all(has)
        kind = _kind([v for v in col if v is not None])
        if not full and any(h and v is None for h, v in zip(has, col)):
            kind = "json"  # absent and None both occur: told apart as null and "null"
        if kind == "json":
            col = [json.dumps(v, sort_keys=False) if h else None for h, v in zip(has, col)]
            json_cols.append(k)
        elif full:
            full_cols.append(k)
        try:
            columns[k] = pa.array(col)
        except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):  # e.g. an int past 64 bits
            columns[k] = pa.array([json.dumps(v, sort_keys=False) if h else None for h, v in zip(has, [r.get(k) for r in records])])
            json_cols.append(k)
            full_cols = [c for c in full_cols if c != k]
    table = pa.table(columns) if columns else pa.table({"_": pa.array([None] * len(records), pa.null())})
    table = table.replace_schema_metadata({_JSON_KEY: json.dumps(json_cols).encode(),
                                           _FULL_KEY: json.dumps(full_cols).encode()})
    buf = io.BytesIO()
    # no dictionary pages: a manifest's columns are mostly unique (uids, paths, hashes), where a
    # dictionary costs bytes; zstd takes the repeated ones ("ok") down as far (73 vs 80 bytes an
    # input file, 19 vs 23 an item, for Objaverse-shaped uids and paths)
    pq.write_table(table, buf, compression="zstd", use_dictionary=False, row_group_size=max(1, row_group))
    return buf.getvalue()


def _table(source, columns: list[str] | None, rows=None):
    import pyarrow.parquet as pq

    f = pq.ParquetFile(io.BytesIO(source) if isinstance(source, bytes) else str(source))
    have = f.schema_arrow.names
    cols = None if columns is None else [c for c in columns if c in have]
    meta = f.schema_arrow.metadata or {}
    table = f.read(columns=cols)
    if rows is not None:
        table = table.take(rows)
    return table, set(json.loads(meta.get(_JSON_KEY, b"[]"))), set(json.loads(meta.get(_FULL_KEY, b"[]")))


_ABSENT = object()


def _values(table, name: str, json_cols: set, full_cols: set) -> list:
    """A column's values, _ABSENT where a record lacks the key."""
    values = table.column(name).to_pylist()
    if name in json_cols:
        return [_ABSENT if v is None else json.loads(v) for v in values]
    if name in full_cols:
        return values
    return [_ABSENT if v is None else v for v in values]


def read_records(source: bytes | str | Path, *, columns: list[str] | None = None, rows=None) -> list[dict]:
    """The records of a parquet file (bytes or a path), as dicts; columns: only these keys;
    rows: only the records at these indices (an integer array), in that order."""
    table, json_cols, full_cols = _table(source, columns, rows)
    names = [n for n in table.column_names if n != "_"]
    cols = {n: _values(table, n, json_cols, full_cols) for n in names}
    return [{n: cols[n][i] for n in names if cols[n][i] is not _ABSENT} for i in range(table.num_rows)]


def read_column(source: bytes | str | Path, name: str) -> list:
    """One column's values (None where a record has no such key, or no record has)."""
    table, json_cols, full_cols = _table(source, [name])
    if name not in table.column_names:
        return [None] * table.num_rows
    return [None if v is _ABSENT else v for v in _values(table, name, json_cols, full_cols)]


def read_array(source: bytes | str | Path, name: str):
    """One typed scalar column as a NumPy array, without a Python object a row (KeyError if absent)."""
    table, _, _ = _table(source, [name])
    if name not in table.column_names:
        raise KeyError(name)
    return table.column(name).to_numpy()


def sha256_of(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
