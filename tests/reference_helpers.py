"""A schema-valid reference.npz for tests that need a file (augment and train CLIs)."""

import numpy as np


def write_still_reference(path, scene, T=90, qpos=None, contact_mask=None, lift=0.1):
    """A schema-valid reference.npz: a still pose (the scene's default, or ``qpos``) with the object
    lifted ``lift`` [m] along a line; ``contact_mask`` (T, K keypoints of the hand's map): the
    keypoints in contact (none by default)."""
    from stages.common.artifacts import provenance, write_npz
    from stages.env.reference import scene_layout, synthetic_reference

    m = scene.mj_model()
    L = scene_layout(m, scene.cfg.palm_body)
    arrays, meta = synthetic_reference(m, L, num_frames=T, qpos=scene.default_qpos() if qpos is None else qpos)
    meta.update(pickup_index=T // 3, use_index=2 * T // 3)
    arrays["object_pos"] = arrays["object_pos"] + np.linspace(0, 1, T)[:, None] * [0.0, 0.0, lift]
    arrays["object_keypoints"] = arrays["object_keypoints"] + np.linspace(0, 1, T)[:, None, None] * [0.0, 0.0, lift]
    arrays["qpos"][:, L.object_qadr:L.object_qadr + 3] = arrays["object_pos"]
    K = len(scene.cfg.keypoints)
    arrays.update({
        "robot_keypoints": np.zeros((T, K, 3)), "human_keypoints": np.zeros((T, K, 3)),
        "status": np.zeros(T, np.int64), "flagged": np.zeros(T, bool), "objective": np.zeros(T),
        "laplacian_energy": np.zeros(T), "max_penetration": np.zeros(T), "iterations": np.ones(T, np.int64),
        "solve_time": np.zeros(T),
        "contact_mask": np.zeros((T, K), bool) if contact_mask is None else np.asarray(contact_mask, bool),
    })
    meta.update({"task": scene.task, "hand": scene.hand, "method": "ik", "object_scale": scene.object_scale,
                 "joint_names": list(scene.joint_names), "keypoint_names": [k.human for k in scene.cfg.keypoints],
                 "keypoint_sites": [k.site for k in scene.cfg.keypoints]})
    from stages.common.pairs import hand_ref

    ref = hand_ref(scene.cfg.path)
    if ref != scene.hand:  # a hand given by path: how train and evaluate find its hand.yaml, as retarget records it
        meta["hand_yaml"] = ref
    write_npz(path, "reference", arrays, provenance("test", {}, [], 0), meta)
    return arrays, meta
