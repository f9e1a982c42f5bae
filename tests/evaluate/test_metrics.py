import torch

from mhc.evaluate.harness import ZeroPolicy, record
from mhc.evaluate.metrics import clip_metrics, selected_bodies
from mhc.evaluate.protocols import build_cases
from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.masks import hide_named_bodies, preset_mask


def test_replaying_the_reference_scores_zero_error_and_success(deepmimic_dataset):
    ref = deepmimic_dataset.get("humanoid3d_walk").frames
    m = clip_metrics(ref.clone(), ref, preset_mask("full"))
    assert m.mpjpe_mm < 1e-3 and m.global_mpjpe_mm < 1e-3 and m.failed_fraction == 0.0
    assert all(m.success.values())


def test_errors_by_hand_on_a_shifted_and_a_displaced_body(deepmimic_dataset):
    ref = deepmimic_dataset.get("humanoid3d_walk").frames[:20]
    sim = ref.clone()
    LAYOUT.view(sim, "global_pos")[:] += torch.tensor([0.3, 0.0, 0.0])  # the whole body shifted 30 cm
    LAYOUT.view(sim, "root_pos")[:] += torch.tensor([0.3, 0.0, 0.0])
    m = clip_metrics(sim, ref, preset_mask("full"))
    assert abs(m.mpjpe_mm) < 1e-3 and abs(m.global_mpjpe_mm - 300.0) < 1e-2  # root-relative vs global
    head = spec.body_index("head")
    sim = ref.clone()
    LAYOUT.view(sim, "global_pos")[:, head, 2] += 1.5  # only the head, 1.5 m off: every frame fails
    full = clip_metrics(sim, ref, preset_mask("full"))
    assert abs(full.mpjpe_mm - 1500.0 / spec.NUM_BODIES) < 1e-2 and full.failed_fraction == 1.0
    assert not full.success["paper"] and full.success["phc"]  # mean error 0.1 m: under PHC's 0.5 m
    without_head = clip_metrics(sim, ref, hide_named_bodies(preset_mask("keypoints"), ["head"]))
    assert without_head.mpjpe_mm < 1e-3 and without_head.success["paper"]  # masks restrict the metrics


def test_selected_bodies_follow_the_mask():
    assert selected_bodies(preset_mask("vr")).nonzero().flatten().tolist() == [
        spec.body_index(b) for b in ("head", "right_hand", "left_hand")]  # fmt: skip
    assert selected_bodies(preset_mask("full")).all()
    assert selected_bodies(preset_mask("root")).nonzero().flatten().tolist() == [0]  # pelvis alone


def test_a_humanoid_holding_still_fails_the_walk(deepmimic_dataset):
    from mhc.dataset import Dataset

    walk = Dataset([deepmimic_dataset.get("humanoid3d_walk")], [1.0])
    case = build_cases(["imitation"], walk, max_frames=150)[0]
    rec = record(ZeroPolicy(), case.episode)[0]
    m = clip_metrics(rec.sim, rec.ref, rec.mask)
    assert rec.sim.shape[0] == 150 and not m.success["paper"] and m.failed_fraction > 0.1
    assert torch.allclose(rec.sim[0], rec.ref[0], atol=1e-4)  # it starts on the reference


def test_catchup_joins_two_pieces_and_starts_out_of_sync(deepmimic_dataset):
    # lying frames of the getup clip stand in for a bank
    fallen = deepmimic_dataset.get("humanoid3d_getup_faceup").frames[:5].clone()
    cases = build_cases(["catchup"], deepmimic_dataset, max_frames=180, seed=3, fallen=fallen)
    assert len(cases) == len(deepmimic_dataset.motions)
    assert {c.setting for c in cases} == {"fallen", "out_of_sync"}
    for c in cases:
        d = c.episode.directive[0]
        assert d.shape[0] == 180 and [s.start for s in c.skip] == [0, 90]
        root = LAYOUT.view(d, "root_pos")
        assert (root[90, :2] - root[89, :2]).norm() < 0.5  # the second piece starts where the first ended
        start = LAYOUT.view(c.episode.init[0], "root_pos")
        assert torch.allclose(start[:2], root[0, :2], atol=1e-4)  # placed at the directive's start
    again = build_cases(["catchup"], deepmimic_dataset, max_frames=180, seed=3, fallen=fallen)
    assert all(torch.equal(a.episode.init, b.episode.init) for a, b in zip(cases, again, strict=True))


def test_the_ghost_of_a_root_relative_directive_sits_on_the_reference(deepmimic_dataset):
    from mhc.evaluate.playback import ghost_positions

    frames = deepmimic_dataset.get("humanoid3d_run").frames[:10]
    mask = preset_mask("proprio_fk").expand(10, -1)  # local positions, root height and heading given
    ghost = ghost_positions(frames, frames, mask)  # the humanoid exactly on the reference
    assert torch.allclose(ghost, LAYOUT.view(frames, "global_pos"), atol=1e-4)


def test_errors_against_a_directive_file_use_only_what_it_gives(deepmimic_dataset):
    ref = deepmimic_dataset.get("humanoid3d_walk").frames[:20]
    mask = preset_mask("proprio_fk").expand(20, -1)
    stored = torch.where(mask, ref, torch.zeros(()))  # what a directive file keeps
    sim = ref.clone()
    m = clip_metrics(sim, stored, mask, complete_reference=False)
    assert m.mpjpe_mm < 1e-3 and m.global_mpjpe_mm < 1e-3 and m.success["paper"]
    wrong = clip_metrics(sim, stored, mask)  # read as a complete reference, the zeros count as errors
    assert wrong.global_mpjpe_mm > 500
