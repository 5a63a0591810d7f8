"""The trajectory optimisation judged on the stress set (``sample_videos/stress.py``): the servo
alone, the Stanley baseline and the optimised servo on each case, and the path library's cold
and warm runs (``python -m pipeline.evaluation.optimise`` prints the table)."""
from __future__ import annotations

import importlib.util
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import numpy as np

from stages.simulate.optimise import OptimiseConfig
from stages.simulate.simulation import SceneOutput, SceneVehicle, simulate_scene

STRESS_SET = Path(__file__).resolve().parents[2] / "sample_videos" / "stress.py"


def stress_set() -> ModuleType:
    """``sample_videos/stress.py`` (beside the clips, not in the installed package)."""
    spec = importlib.util.spec_from_file_location("reenact_stress_set", STRESS_SET)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _run(case, preset, **settings) -> SceneOutput:
    return simulate_scene([SceneVehicle("ego", preset, case.trajectory)], **settings)


def optimisation_s(out: SceneOutput) -> float:
    """Wall time spent on the segments (the lead-in and the final run left out)."""
    return sum(r.wall_s for r in out.segments)


def bench_case(case, preset, library: Path) -> dict:
    """One stress case: max and RMS deviation of each controller, the optimised run's segments,
    and its cold (empty library) and warm (the same library again) optimisation."""
    servo, stanley = _run(case, preset), _run(case, preset, controller="stanley")
    cold = _run(case, preset, optimise=OptimiseConfig(library_path=str(library)))
    warm = _run(case, preset, optimise=OptimiseConfig(library_path=str(library)))
    cold_s, warm_s = optimisation_s(cold), optimisation_s(warm)
    searched = [r for r in cold.segments if r.library != "servo"]
    served = [r for r in warm.segments if r.library != "servo"]
    e_servo, e_opt = servo.vehicles[0].errors, cold.vehicles[0].errors
    return {
        "servo_max_m": e_servo.max_m, "stanley_max_m": stanley.vehicles[0].errors.max_m, "optimised_max_m": e_opt.max_m,
        "optimised_over_servo": e_opt.max_m / e_servo.max_m,
        "servo_rms_m": e_servo.rms_m, "stanley_rms_m": stanley.vehicles[0].errors.rms_m, "optimised_rms_m": e_opt.rms_m,
        "segments": len(cold.segments), "searched": len(searched),
        "below_curve_similarity": sum(r.limit is not None for r in cold.segments),
        "limits": " ".join(sorted({r.limit for r in cold.segments if r.limit})) or "-",
        "rollouts_per_searched_segment": float(np.mean([r.rollouts for r in searched])) if searched else 0.0,
        "warm_rollouts_per_segment": float(np.mean([r.rollouts for r in served])) if served else 0.0,
        "cold_hits": sum(r.library == "hit" for r in cold.segments),
        "cold_s": cold_s, "warm_s": warm_s, "cold_over_warm": cold_s / warm_s,
        "warm_hit_rate": sum(r.library == "hit" for r in served) / len(served) if served else None,
    }  # fmt: skip


def bench_stress() -> dict[str, dict]:
    """Every stress case on one fresh library, in turn: a case's cold run may hit entries an
    earlier case made (``cold_hits``), its warm run meets its own."""
    stress = stress_set()
    with tempfile.TemporaryDirectory(prefix="reenact-library-") as tmp:
        return {case.name: bench_case(case, stress.case_preset(case), Path(tmp) / "library.sqlite") for case in stress.stress_cases()}


def main() -> None:
    for name, row in bench_stress().items():
        print(name, {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)


if __name__ == "__main__":
    main()
