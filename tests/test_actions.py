import numpy as np
import pytest
import torch

from vista_exp.actions.normalizer import Normalizer
from vista_exp.actions.stats import ActionStats
from vista_exp.actions.tokenizer import ActionTokenizer


def test_encode_hand_computed_llama_vocab():
    tok = ActionTokenizer(vocab_size=32000, n_bins=256)
    # bins are -1 + 2k/255; digitize returns the count of bins <= a
    a = np.array([-1.0, 1.0, 0.0, 0.5, 5.0, -3.0])
    np.testing.assert_array_equal(tok.encode(a), [31999, 31744, 31872, 31808, 31744, 31999])


def test_decode_hand_computed():
    tok = ActionTokenizer(vocab_size=32000)
    # id 31808 -> index 32000 - 31808 - 1 = 191 -> centre of [bins[191], bins[192]] = -1 + 383/255
    np.testing.assert_allclose(
        tok.decode(np.array([31808, 31872, 31744, 31999])), [-1 + 383 / 255, 0.0, -1 + 509 / 255, -1 + 1 / 255], atol=1e-12
    )
    # ids below the action range clamp to the top bin centre, as OpenVLA's decode does
    np.testing.assert_allclose(tok.decode(np.array([0])), [-1 + 509 / 255])


def test_action_id_range():
    tok = ActionTokenizer(vocab_size=32000)
    ids = tok.encode(np.linspace(-1.2, 1.2, 5001))
    assert ids.min() == 31744 and ids.max() == 31999 and tok.first_id == 31744


def test_numpy_torch_parity_any_shape():
    tok = ActionTokenizer(vocab_size=1000)
    rng = np.random.default_rng(0)
    a = np.concatenate([rng.uniform(-1.1, 1.1, 40), tok.bins]).reshape(-1, 2, 1)[:135].astype(np.float32)
    ids_np, ids_t = tok.encode(a), tok.encode(torch.from_numpy(a))
    assert ids_t.shape == a.shape and ids_t.dtype == torch.long
    np.testing.assert_array_equal(ids_np, ids_t.numpy())
    np.testing.assert_allclose(tok.decode(ids_np), tok.decode(ids_t).numpy(), atol=1e-7)


def test_round_trip_within_one_bin():
    tok = ActionTokenizer(vocab_size=512)
    a = np.random.default_rng(1).uniform(-1, 1, (64, 7))
    assert np.abs(tok.decode(tok.encode(a)) - a).max() <= 2 / 255 + 1e-9


def _stats():
    return ActionStats(
        q01=[0.0, -2.0, 3.0, 0.0],
        q99=[10.0, 2.0, 3.0, 1.0],
        min=[-1.0, -3.0, 3.0, 0.0],
        max=[11.0, 3.0, 3.0, 1.0],
        mean=[5, 0, 3, 0.5],
        std=[1, 1, 0, 0.5],
        num_transitions=10,
        num_episodes=1,
    )


def test_bounds_q99_hand_computed():
    n = Normalizer(_stats(), mask=[True, True, True, False])
    a = np.array([[5.0, 1.0, 3.0, 1.0], [10.0, -2.0, 3.0, 0.0], [12.0, -5.0, 3.0, 1.0]])
    out = n.normalize(a)
    expected = np.array(
        [[2 * 5 / (10 + 1e-8) - 1, 2 * 3 / (4 + 1e-8) - 1, 0.0, 1.0], [2 * 10 / (10 + 1e-8) - 1, -1.0, 0.0, 0.0], [1.0, -1.0, 0.0, 1.0]]
    )  # clipped to [-1, 1]; constant dim -> 0; gripper untouched
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_unnormalize_inverts_inside_bounds_numpy_and_torch():
    n = Normalizer(_stats(), mask=[True, True, False, False])
    a = np.array([[2.5, 0.5, 7.0, 0.3]])
    back = n.unnormalize(n.normalize(a))
    np.testing.assert_allclose(back, a, atol=1e-6)
    t = torch.tensor(a, dtype=torch.float32)
    np.testing.assert_allclose(n.unnormalize(n.normalize(t)).numpy(), a, atol=1e-5)
    np.testing.assert_allclose(n.normalize(t).numpy(), n.normalize(a), atol=1e-6)


def test_default_mask_leaves_last_dim_and_round_trips_dict():
    n = Normalizer(_stats())
    assert n.mask.tolist() == [True, True, True, False]
    m = Normalizer.from_dict(n.to_dict())
    np.testing.assert_array_equal(m.mask, n.mask)
    assert m.stats == n.stats


def test_stats_from_actions_match_numpy():
    a = np.random.default_rng(2).normal(size=(500, 3))
    s = ActionStats.from_actions(a, num_episodes=4)
    np.testing.assert_allclose(s.q01, np.quantile(a, 0.01, axis=0))
    np.testing.assert_allclose(s.q99, np.quantile(a, 0.99, axis=0))
    np.testing.assert_allclose(s.std, a.std(0))
    assert s.num_transitions == 500 and s.num_episodes == 4


def test_mask_length_mismatch_is_a_clear_error():
    from vista_exp.errors import VistaError

    with pytest.raises(VistaError, match="action_norm_mask"):
        Normalizer(_stats(), mask=[True, False])
