"""A study's output folder: one file per finished realization, the spec's digest, the table, the report.

```
OUT/study.json               the study's digest and name (written first; a resume checks it)
OUT/realizations/<id>.json   one record per finished realization, written as it arrives
OUT/results.json             every record and the summary
OUT/results.csv              one row per realization
OUT/summary.json             the summary alone
OUT/report/index.html        the summary, figures (PNG) and the table's first rows
```

Every file is written by the package's one atomic writer (`_atomic.py`): an
interrupted study leaves whole records or none, never half of one, and running
it again with the same folder skips the realizations already there.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from ..base._errors import InputError
from ._study import Study
from ..io._atomic import atomic_write_bytes, atomic_write_text

OUTPUT_FORMAT = "jaxupdate.study-output/1"


def _finite(x):
    """JSON without NaN: non-finite floats become null."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def dumps(data) -> str:
    return json.dumps(_finite(data), indent=1, allow_nan=False) + "\n"


class StudyStore:
    """The output folder of one study (see the module notes).

    **Arguments:**

    - `folder`: the output folder (created when missing; its parent must exist).
    - `study`: the `Study`; its `digest` must match the folder's, if any.
    - `inputs`: files never to be written over.
    """

    def __init__(self, folder, study: Study, inputs=()):
        self.folder = Path(folder)
        self.study = study
        self.inputs = [p for p in inputs if p]
        self.records_dir = self.folder / "realizations"

    def _fail(self, msg, field="--out"):
        raise InputError(msg, source=str(self.folder), field=field)

    def check(self) -> None:
        """Refuse a folder that cannot hold this study, before any work is done."""
        if self.folder.exists() and not self.folder.is_dir():
            self._fail("exists and is not a folder")
        parent = self.folder.resolve().parent
        if not parent.is_dir():
            self._fail(f"parent folder {parent} does not exist")
        head = self.folder / "study.json"
        if head.exists():
            try:
                old = json.loads(head.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                self._fail(f"study.json is unreadable ({exc}); use another folder", "study.json")
            if old.get("digest") != self.study.digest:
                self._fail(
                    f"holds the results of another study (digest {str(old.get('digest'))[:12]}, this one "
                    f"{self.study.digest[:12]}): the study file or a file it names changed; use another --out "
                    "or remove the folder", "study.json",
                )
        elif self.folder.is_dir() and any(self.folder.iterdir()):
            self._fail("is not empty and holds no study.json; use an empty or new folder")

    def open(self) -> dict[str, dict]:
        """Create the folder (or check it), and return the records already finished, by id."""
        self.check()
        self.records_dir.mkdir(parents=True, exist_ok=True)
        head = self.folder / "study.json"
        if not head.exists():
            atomic_write_text(head, dumps({"format": OUTPUT_FORMAT, "name": self.study.name, "digest": self.study.digest,
                                           "source": self.study.source}), self.inputs)
        wanted = {r.id: r for r in self.study.realizations}
        done = {}
        for p in sorted(self.records_dir.glob("*.json")):
            try:
                rec = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue  # not ours, or unreadable: the realization runs again
            rid = rec.get("id")
            if rid in wanted and rec.get("realization") != wanted[rid].to_json():
                self._fail(f"realization {rid!r} was run with another seed or options; use another --out",
                           f"realizations/{p.name}")
            done[rid] = rec
        return done

    def write(self, record: dict) -> None:
        """One finished realization, atomically, as soon as it arrives."""
        atomic_write_text(self.records_dir / f"{record['id']}.json", dumps(record), self.inputs)

    def finish(self, records: list[dict], summary: dict, report: dict[str, bytes], header, rows) -> dict[str, Path]:
        """The table (JSON and CSV), the summary and the report folder; returns their paths."""
        out = {
            "json": self.folder / "results.json",
            "csv": self.folder / "results.csv",
            "summary": self.folder / "summary.json",
            "report": self.folder / "report" / "index.html",
        }
        atomic_write_text(out["json"], dumps({"format": OUTPUT_FORMAT, "name": self.study.name, "digest": self.study.digest,
                                              "summary": summary, "realizations": records}), self.inputs)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        w.writerows([["" if isinstance(v, float) and not math.isfinite(v) else (repr(v) if isinstance(v, float) else v)
                      for v in row] for row in rows])
        atomic_write_text(out["csv"], buf.getvalue(), self.inputs)
        atomic_write_text(out["summary"], dumps(summary), self.inputs)
        (self.folder / "report").mkdir(exist_ok=True)
        for name, data in report.items():
            atomic_write_bytes(self.folder / "report" / name, data, self.inputs)
        return out
