"""`celldepth serve` on a client-only install names the extra to install instead of a traceback."""

from __future__ import annotations

import importlib

import pytest

from celldepth import cli


def test_missing_server_package_names_the_extra(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real = importlib.import_module

    def fake(name: str, package: str | None = None) -> object:
        if name == "celldepth.serve":
            raise ModuleNotFoundError("No module named 'fastapi'", name="fastapi")
        return real(name, package)

    monkeypatch.setattr(cli.importlib, "import_module", fake)
    with pytest.raises(SystemExit) as exc:
        cli.main(["serve"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "'fastapi'" in err and 'pip install "celldepth[serve]"' in err


def test_a_missing_project_module_is_still_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def fake(name: str, package: str | None = None) -> object:
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)

    monkeypatch.setattr(cli.importlib, "import_module", fake)
    with pytest.raises(ModuleNotFoundError):
        cli.main(["serve"])
