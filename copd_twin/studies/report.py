"""Report output: Markdown, PNG figures (matplotlib, Agg backend), CSV and JSON tables.

A :class:`Report` collects sections from the studies (each study's ``render(summary, report)``
adds its tables, figures and text) and writes ``DIR/report.md``, ``DIR/figures/*.png``,
``DIR/tables/*.csv`` and ``DIR/results.json``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend."""
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def fmt(value, digits: int | str = 3) -> str:
    """A cell: floats with ``digits`` decimals, or significant digits as ``"g4"``."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        if isinstance(digits, str):
            return f"{value:.{int(digits[1:])}g}"
        if value != 0 and (abs(value) < 10 ** -(digits) or abs(value) >= 1e6):
            return f"{value:.{digits}g}" if abs(value) >= 1e6 else f"{value:.2e}"
        return f"{value:.{digits}f}"
    return str(value)


def _cols(columns):
    return [(c[0], c[1], c[2] if len(c) > 2 else 3) for c in columns]


def table_text(rows, columns, indent: str = "  ") -> str:
    """Plain aligned table; ``columns`` = [(key, header[, digits]), ...]; numbers right-aligned."""
    cols = _cols(columns)
    cells = [[h for _, h, _ in cols]] + [[fmt(r.get(k), d) for k, _, d in cols] for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(cols))]
    numeric = [all(isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool)
                   for r in rows) for k, _, _ in cols]
    lines = []
    for j, c in enumerate(cells):
        lines.append(indent + "  ".join(s.rjust(w) if numeric[i] else s.ljust(w)
                                        for i, (s, w) in enumerate(zip(c, widths))).rstrip())
        if j == 0:
            lines.append(indent + "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def table_md(rows, columns) -> str:
    cols = _cols(columns)
    out = ["| " + " | ".join(h for _, h, _ in cols) + " |",
           "|" + "|".join("---" for _ in cols) + "|"]
    out += ["| " + " | ".join(fmt(r.get(k), d) for k, _, d in cols) + " |" for r in rows]
    return "\n".join(out)


def write_csv(path: Path, rows, keys=None) -> None:
    keys = keys or list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in keys})


class Report:
    """A report folder being written: sections of Markdown, figures, tables, results."""

    def __init__(self, out: str | Path, title: str = "copd_twin studies"):
        self.out = Path(out)
        (self.out / "figures").mkdir(parents=True, exist_ok=True)
        (self.out / "tables").mkdir(parents=True, exist_ok=True)
        self.title = title
        self.header: list[str] = []
        self.sections: list[str] = []
        self.results: dict = {}
        self.files: list[Path] = []

    def section(self, title: str, text: str = "") -> None:
        self.sections.append(f"## {title}\n\n{text.strip()}\n" if text else f"## {title}\n")

    def add(self, text: str) -> None:
        self.sections.append(text.strip() + "\n")

    def table(self, name: str, rows, columns, csv_keys=None, caption: str = "") -> None:
        """Add a Markdown table and write the same rows (all values) to tables/NAME.csv."""
        path = self.out / "tables" / f"{name}.csv"
        write_csv(path, rows, csv_keys)
        self.files.append(path)
        cap = f"{caption} " if caption else ""
        self.sections.append(f"{cap}(CSV: [tables/{name}.csv](tables/{name}.csv))\n\n"
                             + table_md(rows, columns) + "\n")

    def figure(self, name: str, fig, caption: str) -> None:
        path = self.out / "figures" / f"{name}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        pyplot().close(fig)
        self.files.append(path)
        self.sections.append(f"![{caption}](figures/{name}.png)\n\n*{caption}*\n")

    def write(self) -> Path:
        md = [f"# {self.title}\n", *self.header, *self.sections]
        path = self.out / "report.md"
        path.write_text("\n".join(md))
        js = self.out / "results.json"
        js.write_text(json.dumps(self.results, indent=1, default=_default, allow_nan=True))
        self.files += [path, js]
        return path


def _default(o):
    try:
        import numpy as np
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:
        pass
    if isinstance(o, (set, tuple)):
        return list(o)
    raise TypeError(type(o).__name__)


def strip_bulk(obj, bulky=("course", "breaths", "curve", "history")):
    """A copy without the long series (time courses, curves) for printing as JSON."""
    if isinstance(obj, dict):
        return {k: strip_bulk(v, bulky) for k, v in obj.items() if k not in bulky}
    if isinstance(obj, list):
        return [strip_bulk(v, bulky) for v in obj]
    return obj
