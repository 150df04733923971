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


def test_the_same_weights_give_the_same_bytes(tmp_path):
    """safetensors writes its metadata in hash-map order; save_fp16 sorts the header."""
    import torch

    from perception.runs import load_fp16, save_fp16

    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4))
    files = []
    for k in range(6):  # the metadata order varied from one save to the next
        files.append(tmp_path / f"w{k}.safetensors")
        save_fp16(model, files[-1], "net", Cfg("d"), {"epoch": 3, "step": 7})
    assert len({f.read_bytes() for f in files}) == 1
    state, cfg = load_fp16(files[0], "net", "weights")
    assert cfg["data"] == "d"
    assert torch.equal(state["0.weight"], model[0].weight.detach().half().float())
