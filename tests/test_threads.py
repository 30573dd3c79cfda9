"""The command chooses its own BLAS threads: one, unless the user set a count (`cli/_threads.py`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from jaxupdate.cli._threads import THREAD_VARIABLES, choose_threads

PROBE = """
import json
from threadpoolctl import threadpool_info
from jaxupdate.cli._threads import choose_threads
before = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
said = choose_threads()
after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
print(json.dumps({"before": before, "after": after, "said": said}))
"""


def _probe(**env):
    clean = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    out = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env}, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout)


def test_without_a_user_setting_every_blas_runs_one_thread():
    # in a fresh process (the limit is process-wide): numpy's and scipy's OpenBLAS both seen, both limited
    r = _probe()
    assert r["before"] and r["after"] == [1] * len(r["before"]) and "limited to 1" in r["said"]


def test_a_user_setting_is_kept():
    r = _probe(OPENBLAS_NUM_THREADS="2")
    assert r["after"] == r["before"] == [2] * len(r["before"]) and "OPENBLAS_NUM_THREADS=2" in r["said"]


def test_an_empty_variable_is_no_setting():
    assert "limited" in _probe(OMP_NUM_THREADS=" ")["said"]
    assert choose_threads({"MKL_NUM_THREADS": "3"}) == "BLAS threads as set by MKL_NUM_THREADS=3"
