"""Run folders: a folder is bound to its config; resuming with another config is refused."""

import json
from dataclasses import dataclass

import pytest

from graspkit.errors import UserError
from perception.runs import open_run


@dataclass(frozen=True)
class Cfg:
    data: str
    lr: float = 0.1
    epochs: int = 3
    zoom: tuple[float, float] = (1.0, 1.0)


def test_a_run_reopens_with_more_epochs_and_a_new_field_at_its_default(tmp_path):
    open_run(tmp_path, Cfg("d"))
    open_run(tmp_path, Cfg("d", epochs=10))  # a finished run trains on
    with pytest.raises(UserError, match="another config"):
        open_run(tmp_path, Cfg("d", lr=0.2))
    # a folder written before `zoom` existed: reopening at the default is the same run, another value is not
    f = tmp_path / "config.json"
    saved = json.loads(f.read_text())
    del saved["config"]["zoom"]
    f.write_text(json.dumps(saved))
    open_run(tmp_path, Cfg("d"))
    f.write_text(json.dumps(saved))
    with pytest.raises(UserError, match="another config"):
        open_run(tmp_path, Cfg("d", zoom=(0.8, 1.25)))
