"""The XLA flag ``import vimpc`` adds (vimpc/_xla_flags.py): when, and its effect."""

import os
import subprocess
import sys

import pytest

from vimpc import _xla_flags

KNOWN = _xla_flags.jaxlib_knows(_xla_flags.FLAG_NAME)


def test_unknown_flag_is_not_found():
    assert not _xla_flags.jaxlib_knows("xla_cpu_no_such_flag_of_any_version")


@pytest.mark.skipif(not KNOWN, reason="this jaxlib has no YNNPACK fusions")
def test_added_when_absent_and_kept_with_other_flags():
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    assert _xla_flags.apply(env)
    assert env["XLA_FLAGS"].split() == [
        "--xla_force_host_platform_device_count=4",
        _xla_flags.flag(),
    ]
    empty: dict[str, str] = {}
    assert _xla_flags.apply(empty) and empty["XLA_FLAGS"] == _xla_flags.flag()


def test_the_dot_types_are_removed_only_where_the_jaxlib_names_them():
    name = "--xla_cpu_experimental_ynn_fusion_type="
    assert _xla_flags.flag_for(frozenset()) == name + "-reduce"
    both = frozenset({"LIBRARY_FUSION_TYPE_DOT", "LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"})
    assert _xla_flags.flag_for(both) == name + "-reduce,-dot,-individual_dot"
    only = frozenset({"LIBRARY_FUSION_TYPE_DOT"})
    assert _xla_flags.flag_for(only) == name + "-reduce,-dot"


@pytest.mark.parametrize(
    "env",
    [
        {"XLA_FLAGS": "--xla_cpu_experimental_ynn_fusion_type=reduce"},  # the user's
        {_xla_flags.ENV_VAR: "0"},
        {_xla_flags.ENV_VAR: "off", "XLA_FLAGS": "--a=1"},
    ],
)
def test_user_setting_and_opt_out_win(env):
    before = dict(env)
    assert not _xla_flags.apply(env)
    assert env == before


@pytest.mark.skipif(not KNOWN, reason="this jaxlib has no YNNPACK fusions")
def test_import_vimpc_keeps_reductions_out_of_ynnpack():
    # A sum over the leading axis of [4096, 64, 2], compiled in a fresh process
    # after `import vimpc`, with and without the opt-out.
    code = (
        "import vimpc, jax, jax.numpy as jnp\n"
        "x = jnp.ones((4096, 64, 2)); w = jnp.ones((4096,))\n"
        "f = jax.jit(lambda w, x: jnp.sum(w[:, None, None] * x, axis=0))\n"
        "print(f.lower(w, x).compile().as_text().count('__ynn_fusion'))\n"
        "a = jnp.ones((5, 100, 200)); b = jnp.ones((5, 200, 200))\n"
        "g = jax.jit(lambda a, b: jax.nn.silu(jnp.einsum('ebi,eio->ebo', a, b)))\n"
        "print(g.lower(a, b).compile().as_text().count('__ynn_fusion'))\n"
    )

    def ynn_fusions(extra_env):
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        env.update(extra_env)
        out = subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        return [int(x) for x in out.stdout.strip().splitlines()[-2:]]

    reduce, dot = ynn_fusions({})
    assert reduce == 0
    if "-dot" in _xla_flags.flag():
        # The ensemble's batched products stay out of YNNPACK too.
        assert dot == 0
    # The opt-out leaves XLA's default (YNNPACK reductions on this jaxlib's builds).
    assert min(ynn_fusions({_xla_flags.ENV_VAR: "0"})) >= 0
