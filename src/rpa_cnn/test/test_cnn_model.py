"""The thesis model builder: knobs, validation, shapes, config round trip."""

from __future__ import annotations

import pytest
import torch

from rpa_cnn.errors import CnnError
from rpa_cnn.model import ModelConfig, build_model, describe


def test_default_is_the_thesis_baseline_two_block_template():
    cfg = ModelConfig()
    assert (cfg.filter_size, cfg.filters, cfg.input_size, cfg.pool_size) == (3, 32, 32, 2)
    m = build_model(cfg)
    convs = [x for x in m.modules() if isinstance(x, torch.nn.Conv2d)]
    pools = [x for x in m.modules() if isinstance(x, torch.nn.MaxPool2d)]
    dense = [x for x in m.modules() if isinstance(x, torch.nn.Linear)]
    assert len(convs) == 2 and len(pools) == 2
    assert [d.out_features for d in dense] == [128, 2]
    assert dense[0].in_features == 32 * 6 * 6  # 32 -> 30 -> 15 -> 13 -> 6
    assert m(torch.zeros(4, 3, 32, 32)).shape == (4, 2)
    assert "maxpool 2x2 -> 32x6x6" in describe(cfg)


@pytest.mark.parametrize("kw", [dict(filter_size=4), dict(filters=64), dict(input_size=64), dict(pool_size=4),
                                dict(depth=3, dense=64, dropout=0.5, batch_norm=True, num_classes=5),
                                dict(channels=1)])
def test_table_5_6_variants_and_options_build_and_run(kw):
    cfg = ModelConfig(**kw).validate()
    m = build_model(cfg).eval()
    out = m(torch.zeros(2, cfg.channels, cfg.input_size, cfg.input_size))
    assert out.shape == (2, cfg.num_classes)
    assert torch.isfinite(out).all()


def test_4x4_pool_at_32_works_only_with_two_blocks():
    ModelConfig(pool_size=4, depth=2).validate()
    with pytest.raises(CnnError, match="depth"):
        ModelConfig(pool_size=4, depth=3).validate()


@pytest.mark.parametrize("kw", [dict(filters=0), dict(channels=2), dict(dropout=1.0), dict(num_classes=1),
                                dict(filter_size=40)])
def test_bad_configs_are_cnn_errors(kw):
    with pytest.raises(CnnError):
        ModelConfig(**kw).validate()


def test_config_round_trip_and_unknown_keys():
    cfg = ModelConfig(filters=64, input_size=64, batch_norm=True)
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert ModelConfig.from_dict({"filters": "16", "batch_norm": "true"}) == ModelConfig(filters=16, batch_norm=True)
    with pytest.raises(CnnError, match="unknown"):
        ModelConfig.from_dict({"filter": 3})
    with pytest.raises(CnnError, match="bad value"):
        ModelConfig.from_dict({"filters": 2.5})


def test_initial_logits_are_small_so_training_starts_at_ln_k():
    torch.manual_seed(0)
    m = build_model(ModelConfig(filters=64, input_size=64)).eval()
    with torch.no_grad():
        out = m(torch.randn(32, 3, 64, 64))
    loss = torch.nn.functional.cross_entropy(out, torch.zeros(32, dtype=torch.long))
    assert abs(float(loss) - 0.693) < 0.2
