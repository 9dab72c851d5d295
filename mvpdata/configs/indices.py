"""Lists of indices as people write them on a command line: '0,3,5-9'."""

from __future__ import annotations


def parse_indices(text: str, option: str) -> tuple[int, ...]:
    """'0,3,5-9' -> (0, 3, 5, 6, 7, 8, 9): whole numbers from 0 and ranges A-B (A <= B, both
    ends given), each index once, in the order written; anything else is a ValueError naming
    the option and the item."""
    out: list[int] = []
    seen: set[int] = set()
    for part in text.split(","):
        item = part.strip()
        a, dash, b = item.partition("-")
        if not (a.isdigit() and (not dash or b.isdigit())):
            raise ValueError(f"{option} {text!r}: {item!r} is not an index or a range A-B of indices from 0 "
                             "(write e.g. 0,3,5-9)")
        lo, hi = int(a), int(b) if dash else int(a)
        if hi < lo:
            raise ValueError(f"{option} {text!r}: the range {item!r} runs backwards (write {hi}-{lo})")
        for i in range(lo, hi + 1):
            if i in seen:
                raise ValueError(f"{option} {text!r}: index {i} is named more than once")
            seen.add(i)
            out.append(i)
    return tuple(out)


def parse_names(text: str | None, every=None) -> list[str] | None:
    """A comma list of names as an option takes it ('open_drawer, turn_tap' -> ['open_drawer',
    'turn_tap']: stripped, empty items dropped, in the order written); 'all' -> sorted(every)
    for an option that takes it (every: all the names); None stays None (the option not given)."""
    if text is None:
        return None
    if every is not None and text.strip() == "all":
        return sorted(every)
    return [t.strip() for t in text.split(",") if t.strip()]
