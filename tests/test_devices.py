"""The `device` fixture offers the CPU and every CUDA device present, so the GPU run covers every device test."""

from types import SimpleNamespace

import conftest
import pytest
import warp as wp


def _fake_cuda(monkeypatch, aliases):
    monkeypatch.setattr(wp, "get_cuda_devices", lambda: [SimpleNamespace(alias=a) for a in aliases])
    monkeypatch.setattr(wp, "is_cuda_available", lambda: bool(aliases))


def test_with_two_cuda_devices_the_fixture_offers_both_marked_cuda(monkeypatch):
    _fake_cuda(monkeypatch, ["cuda:0", "cuda:1"])
    params = conftest._device_params()
    assert [p.values[0] for p in params] == ["cpu", "cuda:0", "cuda:1"]
    assert [p.id for p in params] == ["cpu", "cuda:0", "cuda:1"]
    assert [[m.name for m in p.marks] for p in params] == [[], ["cuda"], ["cuda"]]  # `-m cuda` selects them


def test_without_cuda_the_fixture_offers_the_cpu_alone(monkeypatch):
    _fake_cuda(monkeypatch, [])
    assert [p.values[0] for p in conftest._device_params()] == ["cpu"]


def test_the_fixture_is_built_from_the_devices_present():
    present = ["cpu", *(d.alias for d in wp.get_cuda_devices())]
    assert [p.values[0] for p in conftest.DEVICE_PARAMS] == present


def test_a_collection_missing_a_present_cuda_device_is_an_error():
    def item(device):
        return SimpleNamespace(callspec=SimpleNamespace(params={"device": device}))

    assert conftest.devices_missing([item("cpu"), item("cuda:0")], ["cuda:0"]) == []
    assert conftest.devices_missing([item("cpu"), item("cuda:0")], ["cuda:0", "cuda:1"]) == ["cuda:1"]
    assert conftest.devices_missing([item("cpu"), SimpleNamespace()], ["cuda:0"]) == ["cuda:0"]


@pytest.mark.parametrize("contact_sums", [False, True])
def test_runs_agree_to_the_bit_on_the_cpu_even_with_contact_sums(contact_sums):
    with pytest.raises(AssertionError):
        conftest.assert_same_run([0.0, 1.0], [0.0, 1.0 + 1e-7], "cpu", contact_sums=contact_sums)
    conftest.assert_same_run([0.0, 1.0], [0.0, 1.0], "cpu", contact_sums=contact_sums)
