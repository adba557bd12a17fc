"""One check shared by the sweep and tune spec tests: a bad spec names its field."""

import pytest

from psta.cli import main
from psta.schema import SchemaError


def assert_names_field(load, command: str, path, field: str, out_dir, capsys) -> None:
    """``load(path)`` raises naming ``field``; ``psta COMMAND path`` exits 2 saying so,
    without a traceback and without creating ``out_dir``."""
    with pytest.raises(SchemaError) as err:
        load(path)
    assert f"field '{field}'" in str(err.value)
    assert main([command, str(path), "--out", str(out_dir)]) == 2
    msg = capsys.readouterr().err
    assert msg.startswith(f"psta: error: {command} ") and field in msg and "Traceback" not in msg
    assert not out_dir.exists()
