"""``bench sensors``: the sensor model measured against its specification (docs/SENSORS.md), and
its cost per sample.

* axial depth noise on a plane at 1, 2 and 3 m, beside the formula, for ToF and active stereo;
* the share of the body surface in view of each profile's cameras, on procedural bodies;
* the keypoint estimators' MPJPE, beside what their constants imply and what the spec quotes;
* the time to observe one sample under every profile (ray casting included).
"""

from __future__ import annotations

import time

import numpy as np

from benchmark.harness.records import environment
from benchmark.profilers import BenchOptions
from generators.bodies import load_body_model
from generators.motion import procedural_sequence
from generators.sensors.checks import expected_mpjpe, keypoint_mpjpe, plane_axial_std, seen_fraction
from generators.sensors.observe import SampleKey, observe
from generators.sensors.profiles import AZURE_NFOV, MONO, PROFILES, REALSENSE_D435, RGBD, stereo_sigma_z, tof_sigma_z
from generators.sensors.rig import camera_poses, rig_draw

SPEC_MPJPE_M = {"rgbd": 0.035, "mono": 0.060}     # the spec's approximate figures (root-relative for mono)


def posed_bodies(count: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``count`` procedural Anny bodies (vertices, faces, keypoints), one frame of each clip, on the floor."""
    body = load_body_model("anny")
    out = []
    for i in range(count):
        motion = procedural_sequence(i, count, seed)
        f = motion.num_frames // 2
        batch = body.pose(motion.poses[[f]], motion.trans[[f]], np.zeros((1, len(body.shape_labels))), np.array([np.nan]))
        v, k = batch.vertices[0].astype(np.float64), batch.keypoints[0].astype(np.float64)
        lift = v[:, 2].min()
        v[:, 2] -= lift
        k[:, 2] -= lift
        out.append((v, body.faces, k))
    return out


def run_sensor_bench(bodies: int = 8, seed: int = 0) -> dict:
    planes = []
    for camera, formula in ((AZURE_NFOV, lambda z: float(tof_sigma_z(np.array(z), np.array(0.0)))),
                            (REALSENSE_D435, lambda z: float(stereo_sigma_z(np.array(z), REALSENSE_D435)))):
        for z in (1.0, 2.0, 3.0):
            std, pixels = plane_axial_std(camera, z, seed)
            planes.append({"camera": camera.name, "distance_m": z, "measured_sigma_m": std,
                           "formula_sigma_m": formula(z), "ratio": std / formula(z), "pixels": pixels})
    posed = posed_bodies(bodies, seed)
    seen = {}
    for name, profile in PROFILES.items():
        if not profile.cameras:
            continue
        fractions = []
        for i, (v, faces, k) in enumerate(posed):
            poses = camera_poses(k, rig_draw(seed, f"bench-{i}"))
            fractions.append(seen_fraction(v, faces, [poses[role] for role, _ in profile.cameras], profile.cameras[0][1]))
        seen[name] = {"mean": float(np.mean(fractions)), "min": float(np.min(fractions)), "max": float(np.max(fractions))}
    keypoints = {m.name: {"mpjpe_m": keypoint_mpjpe(m), "root_relative_mpjpe_m": keypoint_mpjpe(m, root_relative=True),
                          "expected_mpjpe_m": expected_mpjpe(m), "spec_m": SPEC_MPJPE_M[m.name]} for m in (RGBD, MONO)}
    times = []
    for i, (v, faces, k) in enumerate(posed):
        t = time.perf_counter()
        observe(tuple(PROFILES), v, faces, k, SampleKey(seed, f"bench-{i}", 0, 10, 30.0, f"bench-{i}-f0010-v0"))
        times.append(time.perf_counter() - t)
    return {"planes": planes, "seen_fraction": seen, "keypoints": keypoints,
            "observe_ms_per_sample": {"median": 1000 * float(np.median(times[1:] or times)), "samples": len(times),
                                      "profiles": list(PROFILES)}}


def run(options: BenchOptions, log=print) -> dict:
    """The sensor model against its specification, printed as it is measured."""
    result = run_sensor_bench(seed=options.seed)
    log(f"{'camera':<20} {'z m':>4} {'measured mm':>12} {'formula mm':>11} {'ratio':>6} {'pixels':>7}")
    for p in result["planes"]:
        log(f"{p['camera']:<20} {p['distance_m']:>4.1f} {1000 * p['measured_sigma_m']:>12.2f} "
            f"{1000 * p['formula_sigma_m']:>11.2f} {p['ratio']:>6.3f} {p['pixels']:>7}")
    log("\nshare of the body surface in view (procedural bodies):")
    for name, s in result["seen_fraction"].items():
        log(f"  {name:<11} mean {100 * s['mean']:.1f} %  (min {100 * s['min']:.1f}, max {100 * s['max']:.1f})")
    log("\nkeypoint error, every joint seen:")
    for name, k in result["keypoints"].items():
        log(f"  {name:<5} MPJPE {1000 * k['mpjpe_m']:.1f} mm (its constants imply {1000 * k['expected_mpjpe_m']:.1f}), "
            f"root-relative {1000 * k['root_relative_mpjpe_m']:.1f} mm; the spec quotes ~{1000 * k['spec_m']:.0f} mm")
    t = result["observe_ms_per_sample"]
    log(f"\nobserving one sample under {', '.join(t['profiles'])}: {t['median']:.0f} ms (median of {t['samples']})")
    return {"bench": "sensors", **result, "environment": environment()}
