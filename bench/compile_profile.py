"""Where a cold numba cache's time goes: every compilation of a command, per kernel.

Run from the project root, with ``PYTHONPATH`` at the checkout to measure::

    python bench/compile_profile.py --log bench/out/compile -- -m pytest -q tests/solver

Runs ``python ARGS`` with ``NUMBA_CACHE_DIR`` set to a new empty directory (as a fresh
clone or install), and with a ``sitecustomize`` module on ``PYTHONPATH`` that makes every
Python process of it (pytest-xdist workers, CLI subprocesses, Dask workers) log each
numba compilation (numba's ``numba:compile`` event: function, closure constants,
signature, thread CPU time, minus the nested compilations it triggered) and each load
from the on-disk cache, one JSON line per event in ``--log``. Then prints the command's
CPU time (user + system of all its processes), the compilation CPU time per function,
the specializations (function, closure, signature) compiled more than once, and the
compilation time per test file.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import resource
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

HOOK = textwrap.dedent('''
    import os

    if os.environ.get("COMPILE_PROFILE_LOG"):
        import hashlib, json, time
        import numpy as _np
        from numba.core import caching as _caching, event as _event

        _log = open(os.path.join(os.environ["COMPILE_PROFILE_LOG"], f"{os.getpid()}.jsonl"),
                    "a", buffering=1)
        _stack = []

        def _test():
            return os.environ.get("PYTEST_CURRENT_TEST", "").rsplit(" ", 1)[0]

        def _closure(function):
            parts = []
            for cell in function.__closure__ or ():
                try:
                    value = cell.cell_contents
                except ValueError:  # an empty cell
                    continue
                if isinstance(value, _np.ndarray):
                    parts.append(hashlib.md5(value.tobytes()).hexdigest()[:6])
                else:
                    parts.append(repr(value)[:20])
            return ",".join(parts)

        class _Listener(_event.Listener):
            def on_start(self, event):
                _stack.append([time.thread_time(), 0.0])

            def on_end(self, event):
                start, nested = _stack.pop()
                cpu = time.thread_time() - start
                if _stack:
                    _stack[-1][1] += cpu
                function = event.data["dispatcher"].py_func
                _log.write(json.dumps({
                    "kind": "compile", "function": f"{function.__module__}.{function.__qualname__}",
                    "closure": _closure(function), "signature": str(tuple(event.data["args"])),
                    "cpu": cpu - nested, "test": _test(), "pid": os.getpid()}) + "\\n")

        _event.register("numba:compile", _Listener())
        _load = _caching.Cache.load_overload

        def _timed_load(self, sig, target_context):
            start = time.thread_time()
            result = _load(self, sig, target_context)
            if result is not None:
                _log.write(json.dumps({"kind": "load", "function": self._name,
                                       "cpu": time.thread_time() - start, "test": _test(),
                                       "pid": os.getpid()}) + "\\n")
            return result

        _caching.Cache.load_overload = _timed_load
''')


def report(log: Path, top: int) -> None:
    """Print the compilation figures of the JSON lines in ``log``."""
    events = [json.loads(line) for path in log.glob("*.jsonl") for line in path.open()]
    compiles = [e for e in events if e["kind"] == "compile"]
    loads = [e for e in events if e["kind"] == "load"]
    print(f"{len(compiles)} compilations, {sum(e['cpu'] for e in compiles):.1f} CPU-s; "
          f"{len(loads)} cache loads, {sum(e['cpu'] for e in loads):.1f} CPU-s; "
          f"{len({e['pid'] for e in events})} processes")
    per_function = collections.defaultdict(list)
    per_specialization = collections.defaultdict(list)
    per_file = collections.Counter()
    for e in compiles:
        per_function[e["function"]].append(e)
        per_specialization[e["function"], e["closure"], e["signature"]].append(e)
        per_file[e["test"].split("::")[0]] += e["cpu"]
    print("\nCPU-s  compilations  signatures  closures  function")
    ranked = sorted(per_function.items(), key=lambda item: -sum(e["cpu"] for e in item[1]))
    for name, found in ranked[:top]:
        print(f"{sum(e['cpu'] for e in found):6.1f} {len(found):6d} "
              f"{len({e['signature'] for e in found}):11d} "
              f"{len({e['closure'] for e in found}):9d}  {name}")
    again = {key: found for key, found in per_specialization.items() if len(found) > 1}
    extra = sum(sum(e["cpu"] for e in found) - max(e["cpu"] for e in found)
                for found in again.values())
    print(f"\n{len(per_specialization)} specializations; {len(again)} compiled more than "
          f"once (in several processes), {extra:.1f} CPU-s of repeated compilation")
    print("\ncompilation CPU-s per test file:")
    for name, cpu in per_file.most_common(top):
        print(f"{cpu:6.1f}  {name or '(outside a test)'}")


def main() -> None:
    """Run the command with the hook and print the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path, required=True, help="folder for the JSON lines")
    parser.add_argument("--top", type=int, default=20)
    parser.add_argument("args", nargs=argparse.REMAINDER, help="-- python arguments")
    options = parser.parse_args()
    args = options.args[1:] if options.args[:1] == ["--"] else options.args
    options.log.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="compile-profile-") as scratch:
        hook = Path(scratch, "hook")
        hook.mkdir()
        (hook / "sitecustomize.py").write_text(HOOK)
        cache = Path(scratch, "numba-cache")
        cache.mkdir()
        path = os.pathsep.join(p for p in (os.environ.get("PYTHONPATH", ""), str(hook)) if p)
        env = {**os.environ, "PYTHONPATH": path, "NUMBA_CACHE_DIR": str(cache),
               "COMPILE_PROFILE_LOG": str(options.log.resolve())}
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        status = subprocess.call([sys.executable, *args], env=env)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    print(f"\nexit status {status}, {wall:.1f} s wall, {cpu:.1f} CPU-s (all processes), "
          f"load average {os.getloadavg()[0]:.1f} at the end")
    report(options.log, options.top)


if __name__ == "__main__":
    main()
