"""Segmenter: canonical metrics on hand-computed cases, windows, soft voting, models, checkpoints."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import torch

from tacumi_transfer.cli.main import main
from tacumi_transfer.errors import InputError
from tacumi_transfer.segmentation.features import (
    FeatureConfig,
    Normaliser,
    SpatialSoftmax,
    camera_encoder,
)
from tacumi_transfer.segmentation.metrics import (
    boundary_f1,
    edit_score,
    evaluate,
    f_counts,
    segments,
)
from tacumi_transfer.segmentation.models import (
    build_model,
    dilated_conv,
    pointwise,
    smoothing_loss,
)
from tacumi_transfer.segmentation.train import (
    Sequence,
    TrainConfig,
    load_segmenter,
    save_segmenter,
    train_segmenter,
)
from tacumi_transfer.segmentation.windows import make_windows, soft_vote
from tacumi_transfer.sync.triggers import filter_trigger_intervals


def test_accuracy_edit_and_f1_on_a_hand_computed_case():
    gt = [0, 0, 1, 1, 1, 2, 2]
    pred = [0, 1, 1, 1, 2, 2, 2]
    s = evaluate([pred], [gt])
    assert s.accuracy == pytest.approx(100 * 5 / 7)
    assert s.edit == pytest.approx(100.0)
    # IoUs 0.5, 0.5, 0.667: every segment a hit up to tau = 0.5
    assert s.f1 == {0.10: pytest.approx(100.0), 0.25: pytest.approx(100.0), 0.50: pytest.approx(100.0)}


def test_regression_last_segment_ends_after_the_last_frame():
    """Old MS-TCN copies ended the last segment at i, not i + 1; a sequence ending inside an action shows it."""
    gt = [1, 1, 2, 2, 2]
    pred = [1, 1, 1, 2, 2]
    assert segments(gt) == ([1, 2], [0, 2], [2, 5])
    # with the fix both IoUs are 2/3; the bug would make the last one 1/2 and fail tau = 0.6
    assert f_counts(pred, gt, 0.6) == (2, 0, 0)


def test_background_on_and_off_are_different_metrics():
    gt = [0, 0, 1, 1, 0, 0, 2, 2]
    pred = [1, 1, 1, 1, 0, 0, 2, 2]
    on = evaluate([pred], [gt], background=(0,))
    off = evaluate([pred], [gt])
    assert on.edit == pytest.approx(100.0) and on.f1[0.5] == pytest.approx(100.0)
    assert off.edit == pytest.approx(75.0)
    assert off.f1[0.5] == pytest.approx(200 * 0.75 / 1.75)  # tp 3, fp 0, fn 1
    assert on.accuracy == off.accuracy == pytest.approx(75.0)  # accuracy always counts background


def test_scores_pool_like_ms_tcn():
    a_gt, a_pred = [1] * 10, [1] * 10
    b_gt, b_pred = [1] * 5 + [2] * 5, [2] * 10
    s = evaluate([a_pred, b_pred], [a_gt, b_gt])
    assert s.accuracy == pytest.approx(75.0)  # 15 of 20 frames, pooled
    assert s.edit == pytest.approx((100 + 50) / 2)  # mean over episodes
    # tp/fp/fn summed: a (1, 0, 0), b (0, 1, 2) at tau 0.5 (IoU 0.5 >= 0.5 for the 2-segment: tp)
    assert f_counts(b_pred, b_gt, 0.5) == (1, 0, 1)
    assert s.f1[0.5] == pytest.approx(200 * (2 / 2) * (2 / 3) / (1 + 2 / 3))


def test_levenshtein_edit_case():
    assert edit_score([1, 1, 2, 3], [1, 2, 2, 4]) == pytest.approx((1 - 1 / 3) * 100)


def test_boundary_f1_with_two_frame_tolerance():
    gt = [0] * 10 + [1] * 10 + [2] * 10
    pred = [0] * 12 + [1] * 13 + [2] * 5
    assert boundary_f1(pred, gt, 2) == pytest.approx(50.0)


def test_soft_voting_matches_a_hand_computed_case():
    probs = np.array([[[0.9, 0.1], [0.6, 0.4], [0.7, 0.3]],
                      [[0.2, 0.8], [0.3, 0.7], [0.1, 0.9]]])
    labels, mean = soft_vote(probs, np.array([0, 2]), 5)
    np.testing.assert_allclose(mean[2], [0.45, 0.55])
    assert labels.tolist() == [0, 0, 1, 1, 1]


def test_windows_over_80_percent_idle_are_dropped():
    labels = np.array([0] * 60 + [1] * 40)
    X, Y, starts = make_windows(np.zeros((100, 3)), labels, 50, 10, max_idle_fraction=0.8)
    assert starts.tolist() == [20, 30, 40, 50]
    assert X.shape == (4, 50, 3) and Y.shape == (4, 50)


def test_windows_cover_every_frame_including_the_tail():
    _, _, starts = make_windows(np.zeros((73, 2)), None, 50, 10)
    assert starts.tolist() == [0, 10, 20, 23]


@pytest.mark.parametrize("arch", ["bilstm", "tcn", "transformer", "mstcn", "mstcn_seq"])
def test_model_output_shapes(arch):
    model = build_model(arch, 532, 5)
    assert model(torch.randn(3, 50, 532)).shape == (3, 50, 5)


@pytest.mark.parametrize("length,dilation", [(50, 1), (50, 16), (7, 16), (1153, 512)])
def test_time_major_convolutions_equal_torch_conv1d(length, dilation):
    # the layers run as matrix products over shifted copies; torch's conv1d is the reference,
    # including sequences shorter than the dilation (every tap outside the sequence is zero)
    torch.manual_seed(length + dilation)
    conv = torch.nn.Conv1d(8, 6, 3, padding=dilation, dilation=dilation)
    one = torch.nn.Conv1d(8, 6, 1)
    x = torch.randn(2, length, 8)
    with torch.no_grad():
        expected = conv(x.transpose(1, 2)).transpose(1, 2)
        np.testing.assert_allclose(dilated_conv(x, conv).numpy(), expected.numpy(), atol=1e-5)
        np.testing.assert_allclose(pointwise(x, one).numpy(), one(x.transpose(1, 2)).transpose(1, 2).numpy(),
                                   atol=1e-5)


def test_camera_encoder_uses_groupnorm_and_spatial_softmax():
    enc = camera_encoder()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in enc.modules())
    assert any(isinstance(m, torch.nn.GroupNorm) for m in enc.modules())
    assert enc(torch.randn(2, 3, 64, 64)).shape == (2, 256)


def test_spatial_softmax_finds_a_bright_spot():
    x = torch.full((1, 1, 9, 9), -10.0)
    x[0, 0, 2, 6] = 10.0
    kx, ky = SpatialSoftmax()(x)[0]
    assert kx == pytest.approx(2 * 6 / 8 - 1, abs=1e-3) and ky == pytest.approx(2 * 2 / 8 - 1, abs=1e-3)


def test_smoothing_loss_is_zero_for_constant_predictions():
    logits = torch.randn(1, 1, 5).repeat(2, 10, 1)
    assert float(smoothing_loss(logits)) == pytest.approx(0.0)


def test_trigger_intervals_become_reference_noise():
    t = np.arange(2000) / 1000.0
    w = np.zeros((2000, 6))
    w[1000:1100] += 50.0  # an artefact
    out = filter_trigger_intervals(t, w, [(1.0, 1.05)], pad_s=0.06)
    assert np.abs(out[1000:1100]).max() < 1e-9  # reference frames are zero: mean 0, std 0
    assert np.array_equal(out[:1000], w[:1000])


def _toy_sequences(seed, n=6, length=300):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        labels = np.zeros(length, dtype=np.int64)
        for start in range(30, length - 60, 90):
            labels[start:start + 30] = 1
            labels[start + 30:start + 50] = 2
            labels[start + 50:start + 53] = 4
        feats = rng.normal(0, 1.0, (length, 6)).astype(np.float32)  # as the 6-D F/T modality
        feats[:, 0] += 2.5 * (labels == 1)
        feats[:, 1] += 2.5 * (labels == 2)
        feats[:, 2] += 2.5 * (labels == 4)
        out.append(Sequence(f"toy{i}", feats, labels))
    return out


def test_training_beats_the_majority_baseline_by_a_wide_margin():
    train, test = _toy_sequences(0), _toy_sequences(1, n=2)
    seg, info = train_segmenter(train, test[:1], FeatureConfig(modalities=("ft",)),
                                TrainConfig(arch="tcn", epochs=15, seed=0), progress=False)
    scores = seg.score(test)
    majority = 100 * np.mean(np.concatenate([s.labels for s in test]) == 0)
    assert scores.accuracy > majority + 20


def test_checkpoint_round_trip_and_refusal(tmp_path):
    train = _toy_sequences(2, n=2)
    cfg = FeatureConfig(modalities=("ft",))
    seg, _ = train_segmenter(train, [], cfg, TrainConfig(arch="bilstm", epochs=1, seed=0), progress=False)
    path = save_segmenter(tmp_path / "m.safetensors", seg)
    back = load_segmenter(path, expect_features=cfg)
    x = train[0].features
    np.testing.assert_allclose(back.predict(x)[1], seg.predict(x)[1], atol=1e-6)
    with pytest.raises(InputError, match="trained on features"):
        load_segmenter(path, expect_features=FeatureConfig(modalities=("ft", "pose")))
    (tmp_path / "junk.safetensors").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable"):
        load_segmenter(tmp_path / "junk.safetensors")


def test_training_is_reproducible_for_a_seed():
    train = _toy_sequences(3, n=2)
    cfg = FeatureConfig(modalities=("ft",))
    a, _ = train_segmenter(train, [], cfg, TrainConfig(arch="tcn", epochs=2, seed=4), progress=False)
    b, _ = train_segmenter(train, [], cfg, TrainConfig(arch="tcn", epochs=2, seed=4), progress=False)
    for (ka, va), (_, vb) in zip(a.model.state_dict().items(), b.model.state_dict().items(), strict=True):
        assert torch.equal(va, vb), ka


def test_metrics_cli_reads_files_and_ms_tcn_result_format(tmp_path, capsys):
    gt_dir, pred_dir = tmp_path / "gt", tmp_path / "pred"
    gt_dir.mkdir()
    pred_dir.mkdir()
    (gt_dir / "ep1.txt").write_text("\n".join(["idle", "idle", "grasped", "grasped", "released"]) + "\n")
    (pred_dir / "ep1.txt").write_text("### Frame level recognition: ###\nidle grasped grasped grasped released\n")
    assert main(["metrics", "--gt", str(gt_dir), "--pred", str(pred_dir), "--background", "idle", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["accuracy"] == pytest.approx(80.0)
    assert {"edit", "f1@10", "f1@25", "f1@50"} <= set(out)
    assert out["edit"] == pytest.approx(100.0)


def test_metrics_cli_mismatched_lengths_is_a_user_error(tmp_path, capsys):
    (tmp_path / "g.txt").write_text("idle\nidle\n")
    (tmp_path / "p.txt").write_text("idle\n")
    assert main(["metrics", "--gt", str(tmp_path / "g.txt"), "--pred", str(tmp_path / "p.txt")]) == 2
    assert "frames" in capsys.readouterr().err


def test_normaliser_uses_training_statistics():
    n = Normaliser.fit([np.array([[0.0], [2.0]]), np.array([[4.0]])])
    assert n(np.array([[2.0]]))[0, 0] == pytest.approx(0.0, abs=1e-6)


def _ft_with_triggers(seed, duration=40.0):
    from tacumi_transfer.sim.sensors import trigger_artefact

    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * 1000)) / 1000.0
    intervals = []
    s = 1.5
    while s < duration - 2:
        pull = rng.uniform(0.3, 0.45)
        intervals += [(s, s + pull, 1), (s + pull, s + pull + 0.05, 2)]
        r = s + pull + rng.uniform(1.5, 3.0)
        intervals.append((r, r + 0.1, 3))
        s = r + rng.uniform(1.5, 3.0)
    slow = np.sin(2 * np.pi * t[:, None] * rng.uniform(0.05, 0.3, 6)) * rng.uniform(0.5, 3, 6)
    w = slow + rng.normal(0, 0.04, (len(t), 6)) + trigger_artefact(t, intervals, rng) + rng.normal(0, 1, 6)
    return t, w, intervals


def test_trigger_model_finds_trigger_events_and_the_filter_removes_them():
    from tacumi_transfer.segmentation.trigger_model import (
        filter_with_model,
        predict_intervals,
        train_trigger_model,
        trigger_sequence,
    )

    train = [trigger_sequence(f"s{i}", *_ft_with_triggers(i)) for i in range(3)]
    model, _ = train_trigger_model(train, [], epochs=12)
    t, w, truth = _ft_with_triggers(10)
    scores = model.score([trigger_sequence("test", t, w, truth)])
    assert min(scores.per_class_f1) > 50  # every trigger class (and none) found
    found = predict_intervals(model, t, w)
    hits = sum(any(s - 0.1 <= fs <= e + 0.1 for fs, fe, _ in found) for s, e, _ in truth)
    assert hits >= 0.9 * len(truth)
    filtered = filter_with_model(model, t, w)
    # inside the lock clicks (fast ringing), away from the replaced intervals' edges, the ring is gone
    inside = np.zeros(len(t), dtype=bool)
    for s, e, kind in truth:
        if kind == 2:
            inside |= (t >= s + 0.01) & (t < e + 0.03)
    for fs, fe, _ in found:
        inside &= ~((np.abs(t - fs) < 0.005) | (np.abs(t - fe) < 0.005))
    quiet = np.ones(len(t), dtype=bool)
    for s, e, _ in truth:
        quiet &= ~((t >= s - 0.2) & (t < e + 0.3))
    noise = np.abs(np.diff(w, axis=0))[quiet[1:]].mean()
    ring_before = np.abs(np.diff(w, axis=0))[inside[1:]].mean()
    ring_after = np.abs(np.diff(filtered, axis=0))[inside[1:]].mean()
    assert ring_before > 1.4 * noise  # the click is there in the raw F/T ...
    assert ring_after < 1.2 * noise  # ... and only sensor-like noise is left after filtering


def test_non_idle_accuracy_counts_only_frames_whose_truth_is_not_idle():
    gt = [0, 0, 0, 0, 1, 1, 2, 2]
    always_idle = [0] * 8
    s = evaluate([always_idle], [gt])
    assert s.accuracy == pytest.approx(50.0)
    assert s.non_idle_accuracy == pytest.approx(0.0)
    half = [0, 0, 0, 0, 1, 0, 2, 0]
    assert evaluate([half], [gt]).non_idle_accuracy == pytest.approx(50.0)
    by_name = evaluate([["idle", "grasped"]], [["idle", "idle"]])
    assert by_name.non_idle_accuracy is None  # no frame to count: not a number made up


def test_stretch_changes_the_pace_and_keeps_the_label_order():
    from tacumi_transfer.segmentation.train import stretch

    x = np.arange(10, dtype=np.float32)[:, None]
    y = np.array([0, 0, 1, 1, 1, 2, 2, 2, 2, 0])
    same_x, same_y = stretch(x, y, 1.0)
    assert np.array_equal(same_x, x) and np.array_equal(same_y, y)
    slow_x, slow_y = stretch(x, y, 3.0)
    assert len(slow_x) == 30
    np.testing.assert_allclose(slow_x[:, 0], np.linspace(0, 9, 30), atol=1e-6)  # linear interpolation
    runs = [int(v) for i, v in enumerate(slow_y) if i == 0 or v != slow_y[i - 1]]
    assert runs == [0, 1, 2, 0]
    assert abs(np.mean(slow_y == 2) - np.mean(y == 2)) < 0.05  # each class keeps its share of time


def test_whole_sequence_training_is_reproducible_and_predicts_every_frame():
    train = _toy_sequences(5, n=3)
    cfg = FeatureConfig(modalities=("ft",))
    tc = TrainConfig.recipe("mstcn_seq", epochs=2, seed=3)
    assert tc.full_sequence and tc.pace_range is not None
    a, _ = train_segmenter(train, [], cfg, tc, progress=False)
    b, _ = train_segmenter(train, [], cfg, tc, progress=False)
    for (ka, va), (_, vb) in zip(a.model.state_dict().items(), b.model.state_dict().items(), strict=True):
        assert torch.equal(va, vb), ka
    labels, probs = a.predict(train[0].features[:137])
    assert labels.shape == (137,) and probs.shape == (137, 5)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-5)


def test_pace_augmentation_carries_a_model_to_a_three_times_slower_operator():
    """Trained at the hand's pace, scored on the same task 3x slower (the teleoperator's pace)."""
    from tacumi_transfer.segmentation.train import stretch

    train, test = _toy_sequences(6, n=4), _toy_sequences(7, n=2)
    slow = [Sequence(s.name, *stretch(s.features, s.labels, 3.0)) for s in test]
    cfg = FeatureConfig(modalities=("ft",))
    plain = TrainConfig.recipe("mstcn_seq", epochs=12, seed=0, pace_range=None, noise_std=0.0)
    augmented = TrainConfig.recipe("mstcn_seq", epochs=12, seed=0)
    scores = {}
    for name, tc in (("plain", plain), ("augmented", augmented)):
        seg, _ = train_segmenter(train, [], cfg, tc, progress=False)
        scores[name] = seg.score(slow)
    # The toy's events are fixed-length bursts: at 3x their duration only a pace-robust model keeps the edit.
    assert scores["augmented"].non_idle_accuracy > 80
    assert scores["augmented"].edit >= scores["plain"].edit


def test_cli_architecture_names_are_the_models_registry():
    from tacumi_transfer.pipeline.segmentation import ARCH_CHOICES
    from tacumi_transfer.segmentation.models import ARCHITECTURES

    assert ARCH_CHOICES == tuple(ARCHITECTURES)


def test_viterbi_finds_the_exhaustive_optimum_of_the_penalised_path_score():
    import itertools

    from tacumi_transfer.segmentation.decode import viterbi

    rng = np.random.default_rng(0)
    allowed = np.array([[1, 1, 0], [0, 1, 1], [1, 0, 1]], dtype=bool)  # a cycle 0 -> 1 -> 2 -> 0
    for _ in range(20):
        p = rng.dirichlet(np.ones(3), size=6)
        penalty = float(rng.uniform(0, 3))

        def score(path, p=p, penalty=penalty):
            if any(not allowed[a, b] for a, b in zip(path[:-1], path[1:], strict=True)):
                return -np.inf
            changes = sum(a != b for a, b in zip(path[:-1], path[1:], strict=True))
            return np.log(p[np.arange(6), list(path)]).sum() - penalty * changes

        best = max(itertools.product(range(3), repeat=6), key=score)
        got = viterbi(p, allowed, penalty, eps=1e-12)
        assert score(tuple(got)) == pytest.approx(score(best))


def test_viterbi_without_penalty_or_grammar_is_the_argmax():
    from tacumi_transfer.segmentation.decode import viterbi

    p = np.random.default_rng(1).dirichlet(np.ones(5), size=200)
    assert np.array_equal(viterbi(p, np.ones((5, 5), dtype=bool), 0.0), p.argmax(axis=1))


def test_viterbi_removes_flicker_and_never_takes_an_unseen_transition():
    from tacumi_transfer.segmentation.decode import allowed_transitions, viterbi

    allowed = allowed_transitions([np.array([0, 0, 1, 1, 2, 2, 0])], 3)
    assert allowed[0, 1] and allowed[1, 2] and allowed[2, 0] and not allowed[1, 0] and not allowed[0, 2]
    p = np.full((60, 3), 0.05)
    p[:20, 0] = p[20:40, 1] = p[40:, 2] = 0.9
    p[10, :] = [0.2, 0.1, 0.7]  # a one-frame flicker into class 2 (0 -> 2 was never seen)
    p[30, :] = [0.7, 0.2, 0.1]  # and back to 0 inside class 1 (1 -> 0 was never seen)
    y = viterbi(p / p.sum(axis=1, keepdims=True), allowed, 2.0)
    assert np.array_equal(y, np.repeat([0, 1, 2], 20))


def test_viterbi_checkpoint_keeps_its_transitions_and_refuses_without_them(tmp_path):
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    train = _toy_sequences(8, n=2)
    cfg = FeatureConfig(modalities=("ft",))
    seg, _ = train_segmenter(train, [], cfg, TrainConfig(arch="tcn", epochs=1, decode="viterbi"), progress=False)
    path = save_segmenter(tmp_path / "v.safetensors", seg)
    back = load_segmenter(path)
    assert np.array_equal(back.allowed, seg.allowed)
    assert np.array_equal(back.predict(train[0].features)[0], seg.predict(train[0].features)[0])
    tensors = load_file(str(path))
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
    del tensors["decoder.allowed"]
    save_file(tensors, str(tmp_path / "bad.safetensors"), metadata=meta)
    with pytest.raises(InputError, match="decoder.allowed"):
        load_segmenter(tmp_path / "bad.safetensors")


def test_stretch_keeps_a_markers_annotated_length_at_any_pace():
    """Regression: pace augmentation stretched the 2-5-frame ``released`` runs up to 4.5x, so ours predicted
    8-19-frame releases on teleop data (seed 2300) and every released segment failed IoU 0.5."""
    from tacumi_transfer.segmentation.train import stretch

    rng = np.random.default_rng(11)
    for _ in range(20):
        factor = float(np.exp(rng.uniform(np.log(0.7), np.log(4.5))))
        y = np.zeros(200, dtype=np.int64)
        marks = []
        for start in range(20, 170, 50):
            n = int(rng.integers(2, 6))
            y[start:start + 25] = 1
            y[start + 25:start + 25 + n] = 4
            marks.append(n)
        x = rng.normal(size=(200, 3)).astype(np.float32)
        _, plain = stretch(x, y, factor)
        sx, sy = stretch(x, y, factor, markers=(4,))
        np.testing.assert_array_equal(sx, stretch(x, y, factor)[0])  # features untouched
        kept = [len(list(g)) for v, g in itertools.groupby(sy) if v == 4]
        stretched = [len(list(g)) for v, g in itertools.groupby(plain) if v == 4]
        # slower: the annotated length; faster: as compressed (never longer than annotated)
        assert kept == [min(n, m) for n, m in zip(marks, stretched, strict=True)]
        # every other class is stretched as before; the frames a marker gives up go to the class after it
        assert np.array_equal(sy[plain != 4], plain[plain != 4])
        assert set(np.unique(sy[(plain == 4) & (sy != 4)])) <= {0}

