"""Every modality converter on the real recordings in ../shared/data: valid directives whose masks select
exactly what the input gives, with plausible sizes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from mhc.convert.joystick import joystick_directive, parse_script, read_command_log
from mhc.convert.keypoints import LEG_LENGTH
from mhc.convert.text import text_directives
from mhc.convert.video import (
    assumed_intrinsics,
    camera_translation,
    monocular_directive,
    multiview_directive,
    read_landmarks,
    read_qca,
    run_mediapipe,
    triangulate,
)
from mhc.convert.vr import vr_directive
from mhc.directive import load_directive, save_directive
from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.masks import PRESETS, hide_bodies, preset_mask
from tests.conftest import shared_file

B = spec.body_index


def _given_bodies(directive, channel="global_pos") -> set[str]:
    m = LAYOUT.view(directive.mask, channel).any(-1).any(0)
    return {spec.BODY_NAMES[i] for i in np.flatnonzero(m.numpy())}


def _round_trip(directive, tmp_path):
    path = tmp_path / f"{directive.name}.npz"
    save_directive(path, directive)
    back = load_directive(path)
    assert torch.equal(back.mask, directive.mask) and torch.allclose(back.values, directive.masked_values())
    return back


def _leg(g, side):
    return ((g[:, B(f"{side}_thigh")] - g[:, B(f"{side}_shin")]).norm(dim=-1)
            + (g[:, B(f"{side}_shin")] - g[:, B(f"{side}_foot")]).norm(dim=-1))  # fmt: skip


@pytest.mark.parametrize("name", ["humanml3d_012314_new_joints.npy", "mdm_results_crosses_arms.npy"])
def test_text_to_motion_gives_a_keypoint_directive_of_a_standing_adult(name, tmp_path):
    directives = text_directives(shared_file("text2motion", name))
    assert len(directives) == (3 if name.startswith("mdm") else 1)
    raw = np.load(shared_file("text2motion", name), allow_pickle=True)
    for d in directives:
        d = _round_trip(d, tmp_path)
        assert torch.equal(d.mask[0], preset_mask("keypoints")) and d.mask.all(0).sum() == len(PRESETS["keypoints"])
        g = LAYOUT.view(d.values, "global_pos")
        assert 1.2 < g[:, B("head"), 2].median() < 1.7  # our head body is the neck joint
        assert abs(float(_leg(g, "left").median()) - LEG_LENGTH) < 0.02
        assert g[:, [B("left_foot"), B("right_foot")], 2].min() > -0.05
        # z-up and handedness: the left hip is on the body's left (+y when facing +x at the start)
        across = g[0, B("left_thigh")] - g[0, B("right_thigh")]
        forward = torch.tensor([across[1], -across[0], 0.0])  # left turned -90° about z
        assert forward[0] > 0.7 * forward.norm()  # HumanML3D starts facing +z, which becomes our +x
    if name.startswith("humanml3d"):  # 170 frames at 20 fps -> 8.45 s -> 254 frames at 30 Hz
        assert directives[0].num_frames == math.floor((raw.shape[0] - 1) / 20 * 30) + 1


def test_vive_log_gives_head_and_hands_by_gamepad_hand(tmp_path):
    path = shared_file("vr", "aframe_vive_tracked-recording.json")
    d = _round_trip(vr_directive(path), tmp_path)
    assert _given_bodies(d) == _given_bodies(d, "global_rot6d") == {"head", "left_hand", "right_hand"}
    assert torch.equal(d.mask.any(0), preset_mask("vr"))
    g = LAYOUT.view(d.values, "global_pos")
    assert abs(d.num_frames / 30 - 29.2) < 0.2
    assert 1.3 < g[:, B("head"), 2].median() < 1.8  # standing: headset 1.6-1.8 m, our neck 11 cm below
    # hands are found on the headset's left / right most of the time
    left_axis = LAYOUT.view(d.values, "global_rot6d")[:, B("head"), 3:]
    side = lambda hand: ((g[:, B(hand)] - g[:, B("head")]) * left_axis).sum(-1)
    assert (side("left_hand") > 0).float().mean() > 0.7 and (side("right_hand") < 0).float().mean() > 0.7
    # left and right come from gamepad.hand, not the keys: swapping the keys changes nothing
    data = json.loads(path.read_text())
    data["left"], data["right"] = data["right"], data["left"]
    swapped = tmp_path / "swapped.json"
    swapped.write_text(json.dumps(data))
    # to 1e-6, not bit for bit: one full-suite run differed once (probably float rounding that depends on where
    # the arrays sit in memory); a swapped hand would be off by ~0.3 m
    again = vr_directive(swapped)
    assert torch.equal(again.mask, d.mask) and torch.allclose(again.masked_values(), d.masked_values(), atol=1e-6)


def test_quest_headset_only_log_gives_the_head_alone_and_skips_the_cut_row(tmp_path):
    with pytest.warns(UserWarning, match="skipped line 9875"):
        d = vr_directive(shared_file("vr", "quest2_center_eye_traj1.txt"))
    assert _given_bodies(d) == {"head"} and _given_bodies(d, "global_rot6d") == {"head"}
    g = LAYOUT.view(d.values, "global_pos")
    assert 1.4 < g[:, B("head"), 2].median() < 1.8 and abs(d.num_frames / 30 - 137.1) < 0.2


def test_joystick_script_integrates_by_hand():
    d = joystick_directive(parse_script("walk 2s; turn left 90; run 1s; crouch 1s"), "j", {})
    assert torch.equal(d.mask[0], preset_mask("root"))
    vel = LAYOUT.view(d.values, "root_lin_vel")[:-1, :2]
    end = vel.sum(0) / 30.0
    assert torch.allclose(end, torch.tensor([2.4, 3.0]), atol=1e-4)  # 2 s at 1.2 m/s along x, 1 s at 3 m/s along y
    heading = LAYOUT.view(d.values, "root_heading")
    assert torch.allclose(heading[-1], torch.tensor([0.0, 1.0]), atol=1e-5)
    assert LAYOUT.view(d.values, "root_pos")[-1, 2] == pytest.approx(0.55)
    assert d.num_frames == 1 + 60 + 30 + 30 + 30
    with pytest.raises(ValueError, match="fly 2s"):
        parse_script("walk 1s; fly 2s")


def test_joystick_command_log_and_upper_body_clip(tmp_path, deepmimic_dataset):
    log = tmp_path / "cmd.csv"
    log.write_text("t,forward,lateral,turn_rate,height,buttons\n0,1.0,0,0,0.88,\n1,1.0,0,0.5,0.88,A\n2,0,0,0,0.6,\n")
    segments, buttons = read_command_log(log)
    d = joystick_directive(segments, "cmd", {"buttons": buttons}, deepmimic_dataset.get("humanoid3d_punch"))
    assert buttons == ["1.000:A"] and d.num_frames == 62
    assert LAYOUT.view(d.mask, "joint_rot6d").any(-1).any(0).sum() == 8  # torso, head and both arms
    yaw = torch.atan2(*LAYOUT.view(d.values, "root_heading")[-1].flip(0))
    assert float(yaw) == pytest.approx(0.5, abs=1e-4)  # 1 s at 0.5 rad/s


def test_multiview_triangulation_of_the_pose2sim_capture(tmp_path):
    views = [read_landmarks(shared_file("video", "mediapipe", f"mediapipe_pose_pose2sim_singleperson_cam0{k}.npz"))
             for k in range(1, 5)]  # fmt: skip
    cameras = read_qca(shared_file("video", "pose2sim_singleperson_Calib.qca.txt"))
    d, stats = multiview_directive(views, cameras)
    d = _round_trip(d, tmp_path)
    assert stats["reprojection_px_median"] < 25.0 and stats["triangulated_fraction"] > 0.9
    g = LAYOUT.view(d.values, "global_pos")
    walked = (g[-1, 0, :2] - g[0, 0, :2]).norm()
    assert 0.4 < walked < 2.0 and d.num_frames == 50  # a walk along the plates, 1.67 s at 60 fps
    assert 1.2 < g[:, B("head"), 2].median() < 1.6
    assert 0.70 < LEG_LENGTH / d.provenance["scale"] < 0.85  # the person's own legs (README: 0.40 + 0.36 m)
    short = views[:3] + [read_landmarks(views[3].source)]
    short[3].image = short[3].image[:80]
    short[3].visibility = short[3].visibility[:80]
    with pytest.raises(ValueError, match="different frame counts"):
        multiview_directive(short, cameras)


def test_monocular_root_translation_against_the_multiview_triangulation():
    views = [read_landmarks(shared_file("video", "mediapipe", f"mediapipe_pose_pose2sim_singleperson_cam0{k}.npz"))
             for k in range(1, 5)]  # fmt: skip
    cameras = read_qca(shared_file("video", "pose2sim_singleperson_Calib.qca.txt"))
    points, _, _ = triangulate(views, cameras)
    truth = points[:, [23, 24]].mean(1)  # hip midpoint, world frame
    lm, cam = views[0], cameras[0]
    for K in (cam.K, assumed_intrinsics(lm.size)):
        shift, ok = camera_translation(lm, K, lm.visibility >= 0.5)
        world = (lm.world[:, [23, 24]].mean(1) + shift - cam.t) @ cam.R  # camera → world
        error = np.linalg.norm(world - truth, axis=1)[ok]
        assert ok.all() and error.mean() < 0.12  # measured 0.083 (calibrated K) and 0.072 m (assumed 60°)


def test_monocular_video_gives_global_positions(tmp_path):
    lm = read_landmarks(shared_file("video", "mediapipe", "mediapipe_pose_pose2sim_singleperson_cam01.npz"))
    d = _round_trip(monocular_directive(lm), tmp_path)  # assumed intrinsics
    given = LAYOUT.view(d.mask, "global_pos").any(-1)
    assert given.any(0).all() and not LAYOUT.view(d.mask, "local_pos").any()
    g = LAYOUT.view(d.values, "global_pos")
    assert 1.2 < g[:, B("head"), 2][given[:, B("head")]].median() < 1.6
    walked = float((g[-1, 0, :2] - g[0, 0, :2]).norm())
    assert 0.5 < walked < 1.2  # the 4-view triangulation gives 0.74 m (before scaling to our legs, x1.10)


def test_monocular_video_without_root_translation_is_root_relative(tmp_path):
    lm = read_landmarks(shared_file("video", "mediapipe", "mediapipe_pose_sports2d_demo.npz"))
    d = _round_trip(monocular_directive(lm, root_translation=False), tmp_path)
    assert not LAYOUT.view(d.mask, "global_pos").any()  # no root translation: no global positions
    given = LAYOUT.view(d.mask, "local_pos").any(-1)
    assert given.any(0).all() and not given.all()  # every body seen at some point, some masked some of the time
    assert LAYOUT.view(d.mask, "root_heading").all(-1).float().mean() > 0.9
    height = LAYOUT.view(d.values, "root_pos")[:, 2]
    assert 0.7 < height.median() < 1.0
    local = LAYOUT.view(d.values, "local_pos")
    assert 0.7 < (local[:, B("head"), 2] - local[:, B("left_foot"), 2])[given[:, B("left_foot")]].median() < 1.4


def test_bad_video_inputs_fail_clearly(tmp_path):
    lm = read_landmarks(shared_file("video", "mediapipe", "mediapipe_pose_sports2d_demo.npz"))
    lm.visibility[:] = 0.0
    with pytest.raises(ValueError, match="no person detected|no frame shows"):
        monocular_directive(lm)
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"not a video at all")
    with pytest.raises(ValueError, match="broken.mp4: OpenCV cannot open"):
        run_mediapipe(broken)
    with pytest.raises(ValueError, match="needs --joint-map"):
        read_landmarks(_npy(tmp_path, np.zeros((5, 17, 3))))
    with pytest.raises(ValueError, match=r"\(T, 17, 3\) for coco17"):
        read_landmarks(_npy(tmp_path, np.zeros((5, 18, 3))), "coco17")


def _npy(tmp_path, array):
    path = tmp_path / "k.npy"
    np.save(path, array)
    return path


def test_precomputed_keypoints_with_a_named_joint_map(tmp_path, deepmimic_dataset):
    # our own walk's body positions written as a COCO-17 array: the converter must give them back
    walk = deepmimic_dataset.get("humanoid3d_walk").frames
    g = LAYOUT.view(walk, "global_pos").numpy()
    coco = np.zeros((walk.shape[0], 17, 3))
    for k, body in {5: "left_upper_arm", 6: "right_upper_arm", 7: "left_lower_arm", 8: "right_lower_arm",
                    9: "left_hand", 10: "right_hand", 11: "left_thigh", 12: "right_thigh", 13: "left_shin",
                    14: "right_shin", 15: "left_foot", 16: "right_foot", 0: "head"}.items():  # fmt: skip
        coco[:, k] = g[:, B(body)]
    d = monocular_directive(read_landmarks(_npy(tmp_path, coco), "coco17", 30.0), scale=False)
    out = LAYOUT.view(d.values, "global_pos").numpy()
    arms = [B(b) for b in ("left_hand", "right_hand", "left_lower_arm", "right_shin", "left_foot")]
    lift = out[:, B("left_foot"), 2].min() - g[:, B("left_foot"), 2].min()
    assert np.abs(out[:, arms] - g[:, arms] - [0, 0, lift]).max() < 0.03  # smoothed by σ = 1 frame
    assert torch.equal(d.mask.any(0), hide_bodies(preset_mask("keypoints"), torch.zeros(15, dtype=torch.bool)))


def test_live_mediapipe_when_installed():
    pytest.importorskip("mediapipe")
    lm = run_mediapipe(shared_file("video", "pose2sim_singleperson_cam01.mp4"))
    saved = read_landmarks(shared_file("video", "mediapipe", "mediapipe_pose_pose2sim_singleperson_cam01.npz"))
    assert lm.world.shape == saved.world.shape
    assert np.median(np.abs(lm.world - saved.world)) < 0.02


def test_every_converter_output_plays(deepmimic_dataset):
    from mhc.directive import Directive
    from mhc.evaluate.harness import ZeroPolicy, record
    from mhc.evaluate.playback import directive_episode

    video = shared_file("video", "mediapipe", "mediapipe_pose_pose2sim_singleperson_cam01.npz")
    directives = [
        text_directives(shared_file("text2motion", "mdm_results_crosses_arms.npy"))[0],
        vr_directive(shared_file("vr", "aframe_vive_tracked-recording.json")),
        joystick_directive(parse_script("walk 1s; turn left 45"), "j", {}),
        monocular_directive(read_landmarks(video)),
        monocular_directive(read_landmarks(video), root_translation=False),
    ]
    for d in directives:
        short = Directive(d.values[:40], d.mask[:40], d.fps, d.modality, d.name)
        episode = directive_episode(short)
        rec = record(ZeroPolicy(), episode)[0]
        assert rec.sim.shape == (40, LAYOUT.size) and torch.isfinite(rec.sim).all()
        assert LAYOUT.view(episode.init[0], "root_pos")[2] > 0.5  # a standing start, even for sparse directives
