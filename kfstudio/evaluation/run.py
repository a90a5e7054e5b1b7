"""``kfstudio eval``: every case and method of the accuracy report, in one run."""

from __future__ import annotations

import datetime
import os
import platform
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from .. import __version__
from ..io.shared import DataMissing
from . import cases as C
from .recognition import (
    detection_figures,
    golf_event_figures,
    stroke_analyses,
    timed_analyses,
)
from .regions import weizmann_region_figures
from .report import write_report
from .tracking import (
    DEFAULT,
    METHOD_HELP,
    confidence_figures,
    region_figures,
    run_methods,
    tracking_figures,
)
from .weizmann import frame_figures, silhouette_figures


def evaluate(out, quick: bool = False, workers: int = 2,
             log: Callable[[str], None] = print) -> dict:
    """Run the report (``quick``: shorter sequences, fewer cases) and write it to ``out``."""
    out = Path(out)
    t0 = time.perf_counter()
    results: dict = {
        "format": "kfstudio-eval", "format_version": 1,
        "run": {"mode": "quick" if quick else "full", "version": __version__,
                "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
                "cpus": os.cpu_count(), "workers": workers, "python": platform.python_version(),
                "machine": platform.machine()},
        "methods": dict(METHOD_HELP), "tracking": {}, "recognition": {"tennis": {}},
        "skipped": {},
    }
    with tempfile.TemporaryDirectory(prefix="kfstudio-eval-") as tmp:
        work = Path(tmp)
        cache = str(work / "cache")

        def tracked(case):
            log(f"tracking {case.name} ({case.truth.n_frames} frames)")
            runs, analyses = run_methods(case, cache, workers, log)
            figures = tracking_figures(case, runs)
            figures["region"] = region_figures(case, analyses["order"][0])
            figures["confidence"] = confidence_figures(case, runs[DEFAULT].joints)
            figures["tuned_on"] = case.tuned_on
            results["tracking"][case.name] = figures
            return analyses

        sample = C.sample_case(work, quick)
        analyses = tracked(sample)
        log("recognition on the sample")
        strokes = C.stroke_libraries(work)

        def recognised(case, done=None):
            results["recognition"]["tennis"][case.name] = detection_figures(
                case, timed_analyses(case, cache, workers, done),
                others=stroke_analyses(case, strokes, cache, workers))

        recognised(sample, analyses)
        for case in C.rendered_recognition_cases(work, quick):
            log(f"recognition on {case.name} ({case.truth.n_frames} frames)")
            recognised(case)
        try:
            for case in C.penn_cases(work, quick):
                tracked(case)
        except DataMissing as exc:
            results["skipped"]["Penn Action strokes"] = str(exc)
        try:
            golf = results["recognition"]["golf"] = {}
            for case in C.penn_golf_cases(work, quick):
                analyses = tracked(case)
                log(f"golf events on {case.name}")
                golf[case.name] = golf_event_figures(case, analyses["order"][0], workers)
        except DataMissing as exc:
            results["skipped"]["Penn Action golf swings"] = str(exc)
        try:
            contact_library = C.penn_contact_library(work)
            for case in C.penn_recognition_cases(work, quick):
                log(f"recognition on {case.name} ({case.truth.n_frames} frames)")
                recognised(case)
                # the stroke's contact, a label that means the same for every player (the
                # start label is each Penn clip's first frame): the contact key frames'
                # stroke, order structure only
                at_contact = replace(case, name=f"{case.name}, contact",
                                     library=contact_library)
                log(f"recognition on {at_contact.name}")
                results["recognition"]["tennis"][at_contact.name] = detection_figures(
                    at_contact, timed_analyses(at_contact, cache, workers, matchers=("order",)),
                    label="forehand_contact")
        except DataMissing as exc:
            results["skipped"]["Penn Action stroke recognition"] = str(exc)
        tracked(C.pose2sim_case(work, quick))
        for case in C.camera_motion_cases(work, quick):
            tracked(case)
        log("regions: panned Weizmann frames")
        try:
            results["regions"] = {"weizmann": weizmann_region_figures(quick, log)}
        except DataMissing as exc:
            results["regions"] = {"weizmann": {"skipped": str(exc)}}
            results["skipped"]["weizmann regions"] = str(exc)
        for key, part in (("weizmann_frames", frame_figures),
                          ("weizmann_silhouettes", silhouette_figures)):
            log(f"recognition: {key}")
            try:
                results["recognition"][key] = part(quick, log)
            except DataMissing as exc:
                results["recognition"][key] = {"skipped": str(exc)}
                results["skipped"][key] = str(exc)
    results["run"]["seconds"] = round(time.perf_counter() - t0, 1)
    write_report(out, results)
    log(f"wrote {out / 'report.md'} in {results['run']['seconds'] / 60:.1f} min")
    return results
