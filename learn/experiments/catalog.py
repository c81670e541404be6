"""Every experiment of a preset: the paper's tables and figures and the ones beyond it, as rows of runs."""

from __future__ import annotations

from learn.experiments.specs import STANDIN, Experiment, ExperimentPreset, Row, RunSpec

EXPERIMENTS = ("tab1", "tab2", "tab3", "tab4", "fig7", "fig8", "grads", "heads", "features", "reverse")


def experiments(p: ExperimentPreset) -> dict[str, Experiment]:
    """Every experiment of a preset, by name."""
    groups = [("all objects", ())] + [(o.removeprefix(STANDIN), (o,)) for o in p.per_object]
    gt = RunSpec("gt-cp")
    tab1 = []
    for g, objs in groups:
        j = RunSpec("joint", objs)
        tab1 += [Row("L_kp / L_cp (separate)", j, "separate", g), Row("L_kp + L_cp (joint)", j, "test", g)]
    tab2 = [Row("image + CP_gt, L_kp", RunSpec("gt-cp", objs), "test", g) for g, objs in groups]
    tab3 = []
    for label, spec in (("L_kp (simulator in the loop)", gt), ("L_force on forceopt-fit pseudo-labels",
                                                                 RunSpec("regress", labels="fit")),
                        ("L_force on the true forces", RunSpec("regress", labels="true"))):
        tab3 += [Row(f"{label}, train", spec, "train"), Row(f"{label}, test", spec, "test")]
    tab4 = [Row("image (s0 predicted)", RunSpec("init-pose")), Row("image + s0_gt (GT-CP model)", gt)]
    held = p.heldout
    pre = RunSpec("gt-cp", p.pretrain)
    fig7 = []
    for k in p.shots:
        fig7.append(Row(f"{k}-shot, pre-trained", RunSpec("gt-cp", held, init_from=pre, shots=k, lr=p.fewshot_lr,
                                                          epochs=p.fewshot_epochs), x=k))
    kmax = max(p.shots)
    fig7.append(Row(f"{kmax}-shot, no pre-training", RunSpec("gt-cp", held, shots=kmax, lr=p.fewshot_lr,
                                                            epochs=p.fewshot_epochs), x=kmax))
    fig7.append(Row("whole training set", RunSpec("gt-cp", held)))
    fig8 = [Row(f"{d:g}°, {m:g} m", gt, "noise", noise=(float(d), float(m)), x=float(d)) for d, m in p.noise]
    grads = [Row("exact (torch replica)", gt)]
    if p.extra_grads:
        grads += [Row("central FD (paper eq. 2, PyBullet)", RunSpec("gt-cp", grad="central")),
                  Row("authors' one-sided FD (PyBullet)", RunSpec("gt-cp", grad="authors"))]
    heads = [Row("net-wrench head (default)", gt), Row("paper's per-finger head", RunSpec("gt-cp", force_head="paper")),
             Row("friction-cone head", RunSpec("gt-cp", force_head="cone"))]
    feats = [Row("random frozen ResNet18", gt),
             Row("pretrained EfficientNet-Lite0", RunSpec("gt-cp", backbone="efficientnet_lite0")),
             Row("perception oracle: the true 2D keypoints", RunSpec("gt-cp", backbone="oracle")),
             Row("random ResNet18, decoder sees the projected keypoints", RunSpec("gt-cp", decoder_keypoints=True)),
             Row("oracle, decoder sees the projected keypoints", RunSpec("gt-cp", backbone="oracle",
                                                                          decoder_keypoints=True))]
    mom = {"backbone": "moments", "motion": "only"}
    tips = {**mom, "contact_prior": "fingertips", "contact_residual": False}
    recipe = {**tips, "decoder_contacts": False, "cone_slack": 0.01, "torque_prior": 0.1}
    regress_fit = Row("regress on forceopt-fit pseudo-labels, moments, motion only",
                      RunSpec("regress", labels="fit", **mom))
    learns = [Row("joint: moments, motion only, fingertip contacts, soft cones, torque prior",
                  RunSpec("joint", **recipe), "test"),
              regress_fit,
              Row("GT-CP, moments, motion only, torque prior 0.1", RunSpec("gt-cp", **mom, torque_prior=0.1)),
              Row("GT-CP, silhouette moments, motion channels only", RunSpec("gt-cp", **mom)),
              Row("GT-CP, oracle, motion channels only", RunSpec("gt-cp", backbone="oracle", motion="only")),
              Row("GT-CP, perception oracle (true 2D keypoints)", RunSpec("gt-cp", backbone="oracle")),
              Row("GT-CP, motion channels only", RunSpec("gt-cp", motion="only")),
              Row("GT-CP (default head)", gt),
              Row("joint (default heads)", RunSpec("joint"), "test"),
              Row("GT-CP, the paper's per-finger head", RunSpec("gt-cp", force_head="paper"))]
    # learns-core, issue 19's must-show table, refines the recipe in steps chosen on val KP (why each:
    # docs/notes.md, "Experiments (issue 21)"). slow: the paper set's slow motions, smoothed
    # (results/learn/diagnosis.md §7)
    slow = {**recipe, "motion_window": 7, "wrench_smooth": 1e-3}
    # stop23: context past the clip end, net force only, looser cones (§8)
    stop23 = {**slow, "motion_context": 3, "torque_residual": False, "cone_slack": 0.3, "torque_prior": 0.0}
    # paper_set: force in the image plane, L_kp as a distance, not its square (§9)
    paper_set = {**stop23, "force_plane": "image", "kp_loss": "distance", "wrench_smooth": 0.1}
    head_inputs = ("backbone", "motion", "motion_window", "motion_context", "torque_residual", "cone_slack",
                   "force_plane")
    core = [Row("joint: the paper set's recipe (force in the image plane, distance loss)",
                RunSpec("joint", **paper_set), "test"),
            Row("regress on forceopt-fit pseudo-labels, the paper set's recipe's head and inputs",
                RunSpec("regress", labels="fit", **{k: v for k, v in paper_set.items() if k in head_inputs})),
            Row("the paper set's recipe's contacts and inputs, the paper's per-finger head, distance loss",
                RunSpec("joint", **tips, force_head="paper", motion_window=7, motion_context=3, kp_loss="distance"),
                "test"),
            Row("joint: stop 23's recipe (3 frames of context, force only, cone slack 0.3)",
                RunSpec("joint", **stop23), "test"),
            Row("joint: stop 23's recipe, force perpendicular to the camera ray",
                RunSpec("joint", **stop23, force_plane="ray"), "test"),
            Row("joint: stop 23's recipe, force perpendicular to the camera ray, distance loss, wrench smoothness 0.1",
                RunSpec("joint", **{**stop23, "wrench_smooth": 0.1}, force_plane="ray", kp_loss="distance"), "test"),
            Row("regress on forceopt-fit pseudo-labels, stop 23's recipe's head and inputs",
                RunSpec("regress", labels="fit", **{k: v for k, v in stop23.items() if k in head_inputs})),
            Row("joint: the recipe, motion smoothed over 7 frames, wrench smoothness 1e-3",
                RunSpec("joint", **slow), "test"),
            Row("joint: the recipe, motion smoothed over 7 frames with 3 frames of context",
                RunSpec("joint", **slow, motion_context=3), "test"),
            Row("joint: the recipe, motion smoothed over 9 frames with 4 frames of context",
                RunSpec("joint", **{**slow, "motion_window": 9}, motion_context=4), "test"),
            Row("joint: the recipe (raw differences, no smoothness)", RunSpec("joint", **recipe), "test"),
            Row("joint: the recipe, motion smoothed over 7 frames", RunSpec("joint", **recipe, motion_window=7),
                "test"),
            Row("joint: the recipe, motion smoothed over 7 frames, wrench smoothness 1e-2",
                RunSpec("joint", **{**slow, "wrench_smooth": 1e-2}), "test"),
            Row("joint: the recipe, motion smoothed over 7 frames, wrench smoothness 1e-3, torque prior 1",
                RunSpec("joint", **{**slow, "torque_prior": 1.0}), "test"),
            regress_fit,
            Row("stop 23's recipe's contacts and inputs, the paper's per-finger head (squared loss)",
                RunSpec("joint", **tips, force_head="paper", motion_window=7, motion_context=3), "test"),
            Row("the recipe's contacts, the paper's per-finger head", RunSpec("joint", **tips, force_head="paper"),
                "test")]
    # the steps to the recipe, one seed each
    ablate = [Row("joint, moments, motion only", RunSpec("joint", **mom), "test"),
              Row("+ mean-contact prior", RunSpec("joint", **mom, contact_prior="mean"), "test"),
              Row("+ mean-contact prior, annotated fingertips as features",
                  RunSpec("joint", **mom, contact_prior="mean", fingertips=True), "test"),
              # the per-finger head has no split and no wrench: soft cones and the torque prior do not apply
              Row("the fingertip prior, the paper's per-finger head", RunSpec("joint", **tips, force_head="paper"),
                  "test"),
              Row("regress on the true forces, moments, motion only", RunSpec("regress", labels="true", **mom)),
              Row("GT-CP, moments, motion only, torque prior 0.01", RunSpec("gt-cp", **mom, torque_prior=0.01)),
              Row("GT-CP, moments, motion only, torque prior 1", RunSpec("gt-cp", **mom, torque_prior=1.0)),
              Row("joint: the recipe, motion smoothed over 7 frames, wrench smoothness 1e-3",
                  RunSpec("joint", **slow), "test")]
    rev = [Row("forward clips (GT-CP model)", gt), Row("+ time-reversed clips (the authors')",
                                                         RunSpec("gt-cp", reverse=True))]
    return {
        "learns": Experiment("learns", "Issue 19: does the model beat physics without learning?",
                             "the paper reports no baseline", tuple(learns),
                             "the model beats the static hold (KP, net force, net torque) on held-out clips"),
        "learns-core": Experiment("learns-core", "Issue 19: the recipe, regress and the paper's head",
                                  "the paper reports no baseline", tuple(core),
                                  "the joint recipe beats the static hold (KP, net force, net torque) and the "
                                  "mean contacts on held-out clips"),
        "learns-ablate": Experiment("learns-ablate", "Issue 19: the steps to the joint recipe, one seed each",
                                    "the paper reports no baseline", tuple(ablate),
                                    "each step's effect on the joint model and the torque"),
        "reverse": Experiment("reverse", "Beyond: time-reversed training clips (the authors' augmentation)",
                              "not in the paper (the authors' release adds them; the paper does not say)",
                              tuple(rev)),
        "tab1": Experiment("tab1", "Tab. 1: contact points and keypoints, separate vs joint", "Plane 8.79e-2 | "
                           "109.73 → 7.97e-2 | 99.89; All 6.83e-2 | 104.57 px → 6.71e-2 | 99.38 px (CP | KP)",
                           tuple(tab1), "(a) joint < separate on CP and KP"),
        "tab2": Experiment("tab2", "Tab. 2: ground-truth contact points as input", "All 102.40 px | 0.237 | 0.273; "
                           "Plane 104.33 | 0.134 | 0.199", tuple(tab2)),
        "tab3": Experiment("tab3", "Tab. 3: simulator in the loop vs L_force regression", "L_kp train 55.96 / "
                           "test 105.60 px; L_force train 59.86 / test 185.33 px (plane)", tuple(tab3),
                           "(b) the simulator-in-the-loop model generalises, L_force regression does not"),
        "tab4": Experiment("tab4", "Tab. 4: predicting the initial state", "plane: s0 predicted 135.80 px | 0.160 "
                           "| 0.496; with s0_gt 128.55 | 0.174 | 0.329", tuple(tab4)),
        "fig7": Experiment("fig7", "Fig. 7: few-shot on held-out objects", "no numbers; 1-shot pre-trained ≈ "
                           "10-shot without pre-training", tuple(fig7),
                           "(c) pre-training helps few-shot"),
        "fig8": Experiment("fig8", "Fig. 8: initial-pose noise (GT-CP model)", "no numbers; KP error grows with the "
                           "noise", tuple(fig8), "(d) error grows with initial-pose noise"),
        "grads": Experiment("grads", "Beyond: exact vs central vs authors' gradients", "not in the paper (it used "
                            "one-sided FD, 0.12 s per call)", tuple(grads)),
        "heads": Experiment("heads", "Beyond: net-wrench vs per-finger vs friction-cone force head", "not in the "
                            "paper (its head is the per-finger one)", tuple(heads)),
        "features": Experiment("features", "Beyond: random vs pretrained frozen features", "not in the paper "
                               "(ImageNet ResNet18)", tuple(feats)),
    }
