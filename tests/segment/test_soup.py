"""The mean of runs' weights (training/soup.py); needs torch (the train extra)."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch", reason="the train extra (torch) is not installed")

from training import nets, soup  # noqa: E402


def _run(tmp_path, name: str, seed: int, network=nets.SepUNet):
    torch.manual_seed(seed)
    net = network()
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-1, 1)
                m.num_batches_tracked.fill_(seed)
    path = tmp_path / f"{name}.pt"
    torch.save({"network": "sepunet", "model": net.state_dict(), "step": 10}, path)
    return net.state_dict(), path


def test_the_soup_is_the_mean_of_every_weight_and_statistic(tmp_path):
    a, pa = _run(tmp_path, "a", 1)
    b, pb = _run(tmp_path, "b", 2)
    out = tmp_path / "soup.pt"
    assert soup.main([str(pa), str(pb), "--out", str(out)]) == 0
    mean = torch.load(out, weights_only=True)["model"]
    assert list(mean) == list(a)
    for k, v in mean.items():
        if v.is_floating_point():
            assert torch.allclose(v, (a[k] + b[k]) / 2, atol=1e-7), k
            assert not torch.equal(v, a[k]) or torch.equal(a[k], b[k]), k
        else:
            assert torch.equal(v, a[k]), k  # the batch counters: the first run's
    net = nets.SepUNet()
    net.load_state_dict(mean)  # a network of the same kind loads it


def test_runs_that_do_not_match_are_refused(tmp_path, capsys):
    _, pa = _run(tmp_path, "a", 1)
    torch.save({"network": "sepunet", "model": {"w": torch.zeros(3)}}, tmp_path / "other.pt")
    assert soup.main([str(pa), str(tmp_path / "other.pt"), "--out", str(tmp_path / "x.pt")]) == 2
    assert "other tensors" in capsys.readouterr().err
    torch.save({"network": "deeplab", "model": torch.load(pa, weights_only=True)["model"]}, tmp_path / "deeplab.pt")
    assert soup.main([str(pa), str(tmp_path / "deeplab.pt"), "--out", str(tmp_path / "y.pt")]) == 2
    assert "different networks" in capsys.readouterr().err
    with pytest.raises(ValueError, match="shape"):
        soup.mean_state([{"w": torch.zeros(3)}, {"w": torch.zeros(4)}])
    assert not (tmp_path / "x.pt").exists() and not (tmp_path / "y.pt").exists()
