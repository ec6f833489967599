"""The engines of this workplace, tested on one machine (a maintainer's tool, not a test).

    python tests/engines.py probe            # this engine's digests of one small trial per
                                             # variant and user model, as JSON
    python tests/engines.py matrix           # `make test-engines`: the engine-bound and
                                             # bit-exact tests, and the probe, under every
                                             # numpy SIMD level x OpenBLAS kernel this
                                             # processor can run; a table
    python tests/engines.py record           # `make record-engine`: add the running engine
                                             # to the fixtures (tests/data/)

numpy picks its loops by the processor's SIMD level at run time, and
``NPY_DISABLE_CPU_FEATURES`` switches levels off; OpenBLAS picks its kernel for the
processor, and ``OPENBLAS_CORETYPE`` names another one. Together they emulate, on one
processor, most of the engines of the machines here (:mod:`prefevo.engine`).

``record`` runs the engine-bound and the bit-exact tests under the running engine with
``PREFEVO_RECORD_ENGINE`` set: the engine-bound tests run although the engine has no
fixture, a digest test with no digest for it records the digest it computes instead of
comparing, and a digest it has is compared as always. Only when every test passes
(the engine is self-consistent: a trial run twice and a resumed one give the same bits,
and the shipped controllers still walk as their tests say) are the engine and the
digests written into tests/data/; check the diff before committing it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path

from prefevo.engine import SIMD_OFF  # what switches numpy down to each level

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
SELECTION = "engine_bound or bit_exact"

#: OpenBLAS kernels that the machines here run (AVX2 Intel, AVX2 AMD, AVX-512, AVX).
KERNELS = ("Haswell", "Zen", "SkylakeX", "Sandybridge")


def probe_configs() -> dict[str, dict]:
    """One small trial per variant and user model (v1, T = 100, 8 robots, 10 generations):
    enough generations that every learned model is trained and used."""
    from prefevo.vocabulary import CONDITIONS

    base = dict(
        seed=11,
        generations=10,
        population=8,
        latency=10,
        train_after_round=10,
        query_interval=2,
        task={"steps": 100},
    )
    configs = {"fs": {**base, "variant": "fs"}}
    for variant in ("ppl", "fs-ppl"):
        for condition in CONDITIONS:
            configs[f"{variant}/{condition}"] = {
                **base,
                "variant": variant,
                "user_model": condition,
            }
    return configs


def cmd_probe(_: argparse.Namespace) -> int:
    from prefevo.config import trial_config
    from prefevo.engine import current_engine, learns
    from prefevo.run.lockstep import run_trial

    sys.path.insert(0, str(ROOT / "tests"))
    from test_trial import digest

    out = {"engine": current_engine(), "trials": {}}
    for name, raw in probe_configs().items():
        config = trial_config(raw)
        out["trials"][name] = {
            "sha256": digest(run_trial(config)),
            "learns": learns(config.variant, config.user_model),
        }
    print(json.dumps(out, sort_keys=True))
    return 0


def _combinations() -> list[tuple[str, str]]:
    from prefevo.engine import numpy_simd

    top = numpy_simd()
    levels = [level for level in SIMD_OFF if level <= top] if top in SIMD_OFF else [top]
    kernels = [k for k in KERNELS if k != "SkylakeX" or top == "X86_V4"]
    return [(level, kernel) for level in sorted(levels, reverse=True) for kernel in kernels]


def _environment(level: str, kernel: str, **more: str) -> dict[str, str]:
    env = {**os.environ, "OPENBLAS_CORETYPE": kernel, **more}
    env.pop("NPY_DISABLE_CPU_FEATURES", None)
    if SIMD_OFF.get(level):
        env["NPY_DISABLE_CPU_FEATURES"] = SIMD_OFF[level]
    return env


def _pytest(env: dict[str, str], report: Path) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "pytest", "-q", "-m", SELECTION, "-p", "no:cacheprovider"]
    command += ["-rs", f"--junitxml={report}"]
    return subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)


def _outcomes(report: Path) -> dict[str, list[str]]:
    outcomes: dict[str, list[str]] = {"passed": [], "skipped": [], "failed": []}
    for case in ElementTree.parse(report).getroot().iter("testcase"):
        name = f"{case.get('classname', '').rsplit('.', 1)[-1]}::{case.get('name')}"
        if case.find("skipped") is not None:
            outcomes["skipped"].append(name)
        elif case.find("failure") is not None or case.find("error") is not None:
            outcomes["failed"].append(name)
        else:
            outcomes["passed"].append(name)
    return outcomes


def cmd_matrix(args: argparse.Namespace) -> int:
    combos = _combinations()
    print(f"{len(combos)} combinations: numpy SIMD level x OpenBLAS kernel; tests: {SELECTION}")
    rows, probes, failures = [], {}, 0
    start = time.monotonic()
    with tempfile.TemporaryDirectory() as folder:
        for level, kernel in combos:
            began = time.monotonic()
            env = _environment(level, kernel)
            report = Path(folder) / f"{level}-{kernel}.xml"
            done = _pytest(env, report)
            outcomes = _outcomes(report) if report.exists() else {"failed": ["(no report)"]}
            probe = subprocess.run(
                [sys.executable, __file__, "probe"], env=env, capture_output=True, text=True
            )
            probes[(level, kernel)] = (
                json.loads(probe.stdout)["trials"] if probe.returncode == 0 else {}
            )
            failures += len(outcomes["failed"]) + (probe.returncode != 0)
            rows.append((level, kernel, outcomes, time.monotonic() - began))
            line = f"  {level} {kernel:<11} passed {len(outcomes['passed']):>3}"
            line += f"  skipped {len(outcomes.get('skipped', [])):>2}"
            line += f"  failed {len(outcomes['failed'])}  ({time.monotonic() - began:.0f} s)"
            print(line, flush=True)
            if outcomes["failed"] and args.verbose:
                print(done.stdout[-4000:])
    print()
    print("| numpy SIMD | OpenBLAS kernel | passed | skipped | failed |")
    print("|---|---|---|---|---|")
    for level, kernel, outcomes, _ in rows:
        skipped = ", ".join(sorted({name.split("[")[0] for name in outcomes.get("skipped", [])}))
        failed = ", ".join(outcomes["failed"])
        print(
            f"| {level} | {kernel} | {len(outcomes['passed'])} | "
            f"{len(outcomes.get('skipped', []))}{' (' + skipped + ')' if skipped else ''} | "
            f"{len(outcomes['failed'])}{' (' + failed + ')' if failed else ''} |"
        )
    print()
    print("Which trials the BLAS kernel decides: the probe's trials whose digest differs")
    print("between kernels at one numpy SIMD level (distinct digests per level):")
    names = sorted({name for trials in probes.values() for name in trials})
    levels = sorted({level for level, _ in probes}, reverse=True)
    print("| trial | learns | " + " | ".join(levels) + " |")
    print("|---|---|" + "---|" * len(levels))
    for name in names:
        cells = []
        learned = "?"
        for level in levels:
            digests = {
                kernel: trials[name]["sha256"]
                for (lv, kernel), trials in probes.items()
                if lv == level and name in trials
            }
            learned = next((str(t[name]["learns"]) for t in probes.values() if name in t), learned)
            cells.append(f"{len(set(digests.values()))} of {len(digests)}")
        print(f"| {name} | {learned} | " + " | ".join(cells) + " |")
    print(f"\n{len(combos)} combinations in {time.monotonic() - start:.0f} s; failures: {failures}")
    return 1 if failures else 0


def cmd_record(_: argparse.Namespace) -> int:
    from prefevo.engine import current_engine, engine_line

    engine = current_engine()
    with tempfile.TemporaryDirectory() as folder:
        recorded = Path(folder) / "digests.json"
        report = Path(folder) / "report.xml"
        done = _pytest({**os.environ, "PREFEVO_RECORD_ENGINE": str(recorded)}, report)
        if done.returncode != 0:
            sys.stdout.write(done.stdout[-6000:])
            print(f"not recorded: the tests failed under {engine_line(engine)}")
            return 1
        digests = json.loads(recorded.read_text()) if recorded.exists() else {}
    sys.path.insert(0, str(ROOT / "tests"))
    import engine_fixtures

    added = engine_fixtures.add_engine(engine, digests)
    print(f"recorded {engine_line(engine)}: {added}")
    print("check `git diff tests/data` before committing it")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("probe").set_defaults(handler=cmd_probe)
    matrix = commands.add_parser("matrix")
    matrix.add_argument("--verbose", action="store_true", help="print failing runs' output")
    matrix.set_defaults(handler=cmd_matrix)
    commands.add_parser("record").set_defaults(handler=cmd_record)
    args = parser.parse_args(argv)
    return int(args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
