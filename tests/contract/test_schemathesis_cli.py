"""Stock schemathesis, its own CLI with every check (``schemathesis run --checks all``), against
two ``celldepth serve`` subprocesses started here: one with a bearer token (sent with ``-H``),
one without (where /openapi.json declares no security and the admin route as off, 403).

Every phase (examples, coverage, fuzzing; stateful has no links to follow), positive and
negative mode, ``--generation-deterministic`` on one worker, so that a run repeats itself, and
a bounded number of examples per operation (``CELLDEPTH_SCHEMATHESIS_CLI_EXAMPLES``, default
100; each configuration takes some 10-20 s beside its server's start). No check is excluded.
The only addition is tests.contract.schemathesis_hooks: real image files and contacts where the
schema can only say "binary", and the path of a model file on the server's disk.

Other seeds (``--seed N`` instead of ``--generation-deterministic``) may report ST202 for a plan
``seed`` just above 2**63 - 1: schemathesis' error feedback reads the server's 422 ("must be an
integer >= 0 and <= 9223372036854775807") and sends such a value as positive data; the schema
(``exclusiveMaximum: 2**63``) and the server agree. With ``[phases.fuzzing] error-feedback =
{enabled = false}`` in a schemathesis.toml those seeds pass.

This starts its own servers (never the server under test), so it is not part of the
``contract`` run against a container.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.contract.conftest import subprocess_server

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = int(os.environ.get("CELLDEPTH_SCHEMATHESIS_CLI_EXAMPLES", "100"))
RUN_TIMEOUT_S = 300
OUTPUT_TAIL_CHARS = 12_000


def schemathesis_command() -> list[str]:
    """The ``schemathesis`` script beside this Python, else the one on PATH."""
    script = Path(sys.executable).with_name("schemathesis")
    found = str(script) if script.exists() else shutil.which("schemathesis")
    if found is None:
        pytest.fail("the schemathesis CLI is not installed (the dev extra has it)")
    return [found]


@pytest.mark.parametrize("authenticated", [True, False], ids=["token", "no-token"])
def test_stock_schemathesis_finds_nothing(authenticated: bool, tmp_path: Path) -> None:
    env = {
        **os.environ,
        "SCHEMATHESIS_HOOKS": "tests.contract.schemathesis_hooks",
        "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
    }
    with subprocess_server(authenticated=authenticated) as server:
        command = [
            *schemathesis_command(),
            "run",
            f"{server.base_url}/openapi.json",
            "--checks",
            "all",
            "--max-examples",
            str(EXAMPLES),
            "--generation-deterministic",
            "--workers",
            "1",
            "--request-timeout",
            "60",
            "--no-color",
        ]
        for name, value in server.auth_headers.items():
            command += ["-H", f"{name}: {value}"]
        # in a folder of its own: no schemathesis.toml is read, and its reports stay there
        done = subprocess.run(
            command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S
        )
    output = (done.stdout + done.stderr)[-OUTPUT_TAIL_CHARS:]
    print(output[-1500:])
    assert done.returncode == 0, output
    assert "8 selected / 8 total" in output, output
