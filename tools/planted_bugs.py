"""Plant known bugs in a scratch copy of ``src/`` and report which tests catch each.

Usage: ``python tools/planted_bugs.py [NAME ...]`` (all bugs by default). Each bug is a
one-place source edit; the named test files of the default suite are run against the
edited copy (``PYTHONPATH`` puts it ahead of the installed package) and the failing
tests are listed. A bug that no test catches is reported as ``SURVIVED`` and the
script exits 1.
"""

from __future__ import annotations

import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]

# name: (file under src/vimpc, old text, new text, test files)
BUGS = {
    "svmpc-neighbour-samples": (
        "planners/svmpc.py",
        "grad = jnp.sum(w * (u - particles[:, None]), axis=1) / noise_std**2",
        "grad = jnp.sum(w * (jnp.roll(u, 1, axis=0) - particles[:, None]), axis=1)"
        " / noise_std**2",
        ["tests/planners/test_svmpc.py", "tests/planners/test_svmpc_reference.py"],
    ),
    "sir-value-not-resampled": (
        "planners/smc.py",
        "            v_next = v_next[ancestors]\n",
        "",
        ["tests/planners/test_smc.py", "tests/planners/test_smc_reference.py"],
    ),
    "mixture-em-responsibilities-over-samples": (
        "distributions/mixture.py",
        "log_eta = joint - jax.nn.logsumexp(joint, axis=0, keepdims=True)",
        "log_eta = joint - jax.nn.logsumexp(joint, axis=1, keepdims=True)",
        [
            "tests/distributions/test_mixture.py",
            "tests/planners/test_sampling_reference.py",
        ],
    ),
    "entropy-bonus-sign": (
        "planners/sampling.py",
        "-dist_fns.log_prob(params, controls), kappa",
        "dist_fns.log_prob(params, controls), kappa",
        [
            "tests/test_optimality.py",
            "tests/planners/test_sampling_limits.py",
            "tests/planners/test_sampling_reference.py",
        ],
    ),
    "svgd-repulsive-sign": (
        "kernels.py",
        "return (driving + repulsive) / particles.shape[0]",
        "return (driving - repulsive) / particles.shape[0]",
        [
            "tests/test_kernels.py",
            "tests/planners/test_svmpc.py",
            "tests/planners/test_svmpc_reference.py",
        ],
    ),
}


def run(name: str) -> list[str]:
    """Plant bug ``name``; return the failing tests (empty if it survived)."""
    rel, old, new, tests = BUGS[name]
    with tempfile.TemporaryDirectory() as tmp:
        src = pathlib.Path(tmp) / "src"
        shutil.copytree(ROOT / "src", src)
        path = src / "vimpc" / rel
        text = path.read_text()
        if text.count(old) != 1:
            raise SystemExit(f"{name}: the text to replace is not found once in {rel}")
        path.write_text(text.replace(old, new))
        env = dict(os.environ, PYTHONPATH=str(src))
        out = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
        )
    return re.findall(r"^FAILED (\S+)", out.stdout, re.MULTILINE)


def main() -> int:
    """Plant the named bugs (all by default); exit 1 if any survived."""
    names = sys.argv[1:] or list(BUGS)
    survived = 0
    for name in names:
        failed = run(name)
        status = f"caught by {len(failed)} tests" if failed else "SURVIVED"
        print(f"{name}: {status}", flush=True)
        for test in failed:
            print(f"    {test}", flush=True)
        survived += not failed
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
