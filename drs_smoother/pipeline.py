"""An estimation case run end to end: the log read and checked, the camera source chosen, the start and
the bias model decided, the filter or a smoother run, the estimate CSV (+ TUM), its sidecar and an
optional Rerun recording written (`run_estimation`). The command line's `filter` and `smooth` build an
EstimationCase from their flags and print; `replay` and `tune` use the steps they share with it
(`estimation_log`, `resolve_variant`, `contact_policy`, `estimate_bias`). Errors are SettingErrors
naming the case's fields (cli.FLAG_OF maps them to flags)."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from .errors import DrsError, SettingError
from .messages import note, said, warning
from .options import ContactPolicy, Covariances, EstimatesOutput, Option, SmootherMode, Variant

RELATIVE = "relative"           # the case's variant for estimation relative to the surface (relative.py)


@dataclass(frozen=True)
class EstimationCase:
    """What to estimate and where to write it. smoother None runs the filter. variant: a Variant name,
    "relative" (relative to the surface from the foot IMUs) or None (the richest the log supports);
    contacts None: support with one or two feet, all with more; bias None: the log's data decide
    (bias_choice.py); noise: metadata.json noise keys overridden; init: a start spec (initial.py) or
    None (the heading search from the accelerometer's roll/pitch); options: what the sidecar records as
    the run's options (the command line's flags; default: this case's fields)."""

    log: Path
    output: Path
    smoother: SmootherMode | None = None
    variant: str | None = None
    contacts: ContactPolicy | None = None
    bias: bool | None = None
    debounce_s: float = 0.02
    noise: dict = field(default_factory=dict)
    init: str | None = None
    keyframe_hz: float | None = None
    lag_s: float = 1.0
    covariances: Covariances = Covariances.MARGINALS
    cov_every: int = 10
    estimates: EstimatesOutput = EstimatesOutput.ONLINE
    tum: bool = False
    rerun: Path | None = None
    options: dict | None = None
    contact_gate_nis: float | None = None         # FilterConfig.contact_gate_nis (the filter, a smoother's front end)
    contact_gate_reanchor: int = 1                # FilterConfig.contact_gate_reanchor
    touchdown_speed_m_s: float | None = None      # FilterConfig.touchdown_speed_m_s
    contact_probability: bool = False             # FilterConfig.contact_probability
    contact_huber_k: float | None = None          # SmootherConfig.contact_huber_k
    flat_feet: bool = False                       # the filter's FilterConfig.flat_feet, the smoothers' SmootherConfig's

    def __post_init__(self):
        object.__setattr__(self, "log", Path(self.log))
        object.__setattr__(self, "output", Path(self.output))
        if self.rerun is not None:
            object.__setattr__(self, "rerun", Path(self.rerun))
        if self.smoother is not None:
            object.__setattr__(self, "smoother", SmootherMode.of(self.smoother, "smoother"))
        if self.variant is not None and self.variant != RELATIVE:
            object.__setattr__(self, "variant", Variant.of(self.variant, "variant"))
        if self.contacts is not None:
            object.__setattr__(self, "contacts", ContactPolicy.of(self.contacts, "FilterConfig.contacts"))
        object.__setattr__(self, "covariances", Covariances.of(self.covariances))
        object.__setattr__(self, "estimates", EstimatesOutput.of(self.estimates, "smooth_fixed_lag.estimates"))
        if self.smoother == SmootherMode.BATCH and self.estimates != EstimatesOutput.ONLINE:
            raise SettingError("smooth_fixed_lag.estimates", "only with the fixed-lag smoother (the batch smoother "
                                                            "has one estimate per keyframe)")

    @property
    def name(self) -> str:
        """The estimator as the sidecar and the recording name it: filter, smooth batch, smooth fixed-lag."""
        return "filter" if self.smoother is None else f"smooth {self.smoother}"


@dataclass
class EstimationRun:
    """A case's results: the estimate written, the estimator's result (FilterResult or SmootherResult) and
    its statistics, the camera source (sources.CameraSource, None without one), the relative frame
    (relative.RelativeFrame, None in the world) and the files written (setting -> path)."""

    estimate: object
    result: object
    camera: object
    frame: object
    outputs: dict
    summary: str

    @property
    def filter_stats(self):
        """The filter's FilterStats (a smoother's front end's)."""
        s = self.result.stats
        return getattr(s, "front_end", None) or s


def run_estimation(case: EstimationCase, progress: bool = True) -> EstimationRun:
    """Run a case end to end (module docstring); outputs are checked before any work and written whole."""
    from .estimates import write_estimate_csv, write_tum
    from .inekf import FilterConfig
    from .progress import Progress
    fingerprint = check_case_outputs(case)
    variant = resolve_variant(case.log, case.variant)
    recording = read_recording(case)
    config = FilterConfig(variant=filter_variant(variant), debounce_s=case.debounce_s,
                          estimate_bias=estimate_bias(variant, case.bias), contact_gate_nis=case.contact_gate_nis,
                          contact_gate_reanchor=case.contact_gate_reanchor, touchdown_speed_m_s=case.touchdown_speed_m_s,
                          contact_probability=case.contact_probability,
                          flat_feet=case.flat_feet and case.smoother is None)
    log, source, frame, init, config = estimation_inputs(case, variant, config,
                                                         on_read=say_if_compiling if progress else None)
    warn_debounce(log, case.debounce_s)
    bar = Progress(f"filter ({variant}, contacts: {config.contacts})" if case.smoother is None
                   else f"smooth ({case.smoother})") if progress else None
    result, est = (_run_filter if case.smoother is None else _run_smoother)(case, log, config, init, bar)
    out = write_estimate_csv(est, case.output)
    outputs = {"output": out}
    drop_old_sidecar(case.output)
    summary = (f"{len(est.t)} estimates" if case.smoother is None else result.stats.summary()) + f" -> {out}"
    if case.tum:
        outputs["tum"] = write_tum(est, Path(case.output).with_suffix(".tum"))
        summary += f", TUM -> {outputs['tum']}"
    if bar is not None:
        bar.done(": " + summary)
    if case.smoother is not None:
        for line in result.stats.notes():
            note(line)
    stats = result.stats if case.smoother is None else result.stats.front_end
    report_stats(stats if frame is None else replace(stats, fallback_steps=0), source)
    options = dict(case.options) if case.options is not None else _case_options(case)
    options.update(variant=str(variant), contacts=str(config.contacts))
    side = write_sidecar(case, options, est, source, frame, fingerprint)
    if side is not None:
        outputs["sidecar"] = side
    if recording is not None:
        outputs["rerun"] = write_rerun(case.rerun, recording, est, case.name.replace(" ", "-"), frame)
    return EstimationRun(est, result, source, frame, outputs, summary)


def _run_filter(case, log, config, init, bar):
    from .inekf import run_filter
    run_config = replace(config, cov_every=10 ** 9, std_every=1)                 # std columns
    if config.estimate_bias is None:
        from .bias_choice import choose_bias_model
        choice = choose_bias_model(log, run_config, init, progress=bar)
        result = choice.result
        note(choice.note())
    else:
        result = run_filter(log, run_config, init, progress=bar)
    return result, result.estimate()


def _run_smoother(case, log, config, init, bar):
    from .smoother.batch import front_end_config, smooth_batch
    from .smoother.fixed_lag import WindowStates, smooth_fixed_lag
    from .smoother.graph import SmootherConfig
    front = None
    smoother_config = SmootherConfig(keyframe_hz=case.keyframe_hz or SmootherConfig.keyframe_hz, filter=config,
                                     contact_huber_k=case.contact_huber_k, flat_feet=case.flat_feet)
    if case.flat_feet:              # the soles' orientations checked before any filter runs
        from .smoother.batch import sole_rotations_of
        sole_rotations_of(log, SmootherConfig(filter=config, flat_feet=True))
    if config.estimate_bias is None:
        from .bias_choice import choose_bias_model
        from .inekf.config import default_initial_state
        if init is None:
            init = default_initial_state(log, config, False)
        windows = (None if case.smoother == SmootherMode.BATCH else
                   (lambda: WindowStates(smoother_config, case.lag_s)))      # (the fixed-lag front end's window starts)
        choice = choose_bias_model(log, front_end_config(config), init, progress=bar, states_at_kinematics=True,
                                   keeper=windows)
        log, config, init, front = choice.log, choice.config, choice.init, choice.result    # the kept run: the front end
        note(choice.note())
        smoother_config = replace(smoother_config, filter=config)
    if case.smoother == SmootherMode.BATCH:
        result = smooth_batch(log, smoother_config, init, covariances=case.covariances, progress=bar, front=front)
    else:
        result = smooth_fixed_lag(log, smoother_config, case.lag_s, init, covariances=case.covariances,
                                  progress=bar, cov_every=case.cov_every, estimates=case.estimates, front=front)
    return result, result.estimate()


def say_if_compiling(build: bool = True) -> None:
    """A note before the first run of a fresh install: the compiled filter core is built then (engine.compile_notice),
    with build by two processes at once (compile_plan.build)."""
    from .inekf.engine import compile_notice
    line = compile_notice()
    if line:
        note(line)
        if build:
            from .compile_plan import build as build_core
            build_core()


def _case_options(case: EstimationCase) -> dict:
    """The case's settings as the sidecar records them (no paths: the sidecar has the log's)."""
    skip = ("log", "output", "options", "rerun")
    out = {k: (str(v) if isinstance(v, Option) else v) for k, v in vars(case).items() if k not in skip}
    out["rerun"] = None if case.rerun is None else str(case.rerun)
    return out


# ---- the steps (filter, smooth, replay and tune share them) ----

def with_noise(log, noise: dict | None):
    """The log with noise's entries over its metadata's noise."""
    if not noise:
        return log
    meta = replace(log.metadata, noise={**log.metadata.noise, **noise})
    return replace(log, metadata=meta)


def estimation_log(path, variant: str, noise: dict | None = None, relative_hint: bool = True):
    """The log an estimator runs on, without its ground truth (and with noise over its noise): refused
    in one line when no estimate of it could be right (log_checks), with a note on what the estimate
    will not cover."""
    from .log_checks import check_log
    from .logs import read_log
    log = with_noise(read_log(path, groundtruth=False), noise)
    for line in check_log(log, uses_surface=variant != Variant.STATIC_CONTACT, relative_hint=relative_hint):
        note(line)
    return log


def check_case_outputs(case: EstimationCase) -> str | None:
    """The output (and the TUM file beside it) must be new files or files of no input of the run: checked
    before the work. Returns the log's fingerprint as read now (for the sidecar), None for a direct output."""
    from .atomic import check_outputs, is_direct
    from .provenance import sidecar_path
    outputs = {"output": case.output}
    direct = is_direct(case.output)
    if not direct:
        outputs["the estimate's sidecar"] = sidecar_path(case.output)
    if case.tum:
        if direct:
            raise SettingError("tum", f"not with output {case.output} (the TUM file goes beside the estimate file)")
        outputs["tum"] = Path(case.output).with_suffix(".tum")
    if case.rerun:
        from .rerun_export import require_rerun
        require_rerun()
        outputs["rerun"] = case.rerun
    from .initial import init_input
    extra = [p for p in [init_input(case.init)] if p is not None and p.is_file()]
    check_outputs(outputs, inputs=[case.log, *extra])
    if direct:
        return None
    from .provenance import log_fingerprint
    return log_fingerprint(case.log)                # the log as this run reads it (before it is read)


def read_recording(case: EstimationCase):
    """For a Rerun recording, the log with its ground truth, read before the work (a fault in it stops
    the run before any output is written); None without one."""
    if not case.rerun:
        return None
    from .logs import read_log
    return read_log(case.log)


def write_rerun(path, log, est, name: str, frame=None) -> Path:
    """The Rerun recording: the estimate with the log's ground truth (in a relative estimate's frame) and
    surface."""
    from .rerun_export import write_rrd
    truth = None
    if frame is not None:
        from .relative import truth_stream_in_relative_frame
        if log.groundtruth is not None:
            try:
                truth = truth_stream_in_relative_frame(log, frame.as_dict())      # S' is placed with surface.csv
            except DrsError as exc:
                note(f"--rerun: the truth is not drawn ({exc})")
        log = replace(log, surface=None, groundtruth=None, groundtruth_feet=None)
    out = write_rrd(path, log, est, name, truth)
    note(f"--rerun: {out} (open it with `rerun {path}`)")
    return out


def drop_old_sidecar(output) -> None:
    """A previous run's EST.json goes once the new EST.csv is in place: if the new sidecar cannot be
    written, none is left to describe an estimate it does not belong to (a failed CSV write leaves
    both old files)."""
    from .atomic import is_direct
    from .provenance import sidecar_path
    if is_direct(output):                   # a device or a pipe has no sidecar
        return
    side = sidecar_path(output)
    if side.is_file():
        side.unlink()


def write_sidecar(case: EstimationCase, options: dict, est, camera, frame, fingerprint: str | None) -> Path | None:
    """EST.json beside EST.csv: the source log, the estimator, its options, the frame of a relative
    estimate (relative.RelativeFrame), the notes and warnings the run printed; None for a direct output."""
    from .atomic import is_direct
    from .provenance import log_fingerprint, write_sidecar as write
    if is_direct(case.output):              # no EST.json beside a device or a pipe
        return None
    if fingerprint is not None and log_fingerprint(case.log) != fingerprint:
        warning(f"{case.log} changed during the run: the sidecar vouches for the log as it was read at the start")
    options = {**options, "camera": "base poses" if camera is not None and not camera.skipped else "none"}
    if frame is not None:
        options["frame"] = frame.as_dict()
    return write(case.output, case.log, case.name, options, est.t, messages=said(), fingerprint=fingerprint)


def contact_policy(contacts, log) -> ContactPolicy:
    """contacts, or its default for the log: all with more than two feet (said in a note), else support."""
    if contacts is not None:
        return ContactPolicy.of(contacts, "FilterConfig.contacts")
    if len(log.foot_names) <= 2:
        return ContactPolicy.SUPPORT
    note(f"{len(log.foot_names)} feet: --contacts all (one contact column per foot on the ground; "
         "--contacts support for a single support foot, Gao & Gu's contact model)")
    return ContactPolicy.ALL


def resolve_variant(log_path, variant: str | None) -> str:
    """variant, or the richest the log supports (estimators.variant_for_log, said in a note)."""
    if variant is not None:
        return variant
    if not Path(log_path).is_dir():
        return Variant.PROPOSED                  # (reading the log says what is wrong with it)
    from .estimators import variant_for_log
    variant, why = variant_for_log(log_path)
    note(f"--variant {variant} ({why})")
    return Variant(variant)


def estimate_bias(variant: str, bias: bool | None) -> bool | None:
    """True or False as asked, else None: the log's data decide (bias_choice.py). Relative to the surface
    only an explicit True estimates them (the foot IMUs' biases are not modelled, and the virtual IMU's
    would turn with the joints)."""
    if variant == RELATIVE:
        return bool(bias)
    return bias


def filter_variant(variant: str) -> Variant:
    """The FilterConfig variant of a case's variant (relative: proposed, on the relative log)."""
    return Variant.PROPOSED if variant == RELATIVE else Variant(variant)


def estimation_inputs(case: EstimationCase, variant: str, config, on_read=None):
    """(log, camera source, relative frame, initial state, filter config) an estimator runs: the log
    with its camera resolved, or relative to the surface the log in relative form (relative.py).
    on_read(): called once the log is read and checked, before any estimator runs (the compile notice: a
    log that cannot be read is one line, without it)."""
    from .sources import resolve_camera
    if variant != RELATIVE:
        log = estimation_log(case.log, variant, case.noise)
        if on_read is not None:
            on_read()
        log, source = resolve_camera(log)
        config = replace(config, contacts=contact_policy(case.contacts, log))
        init = None
        if not case.init:
            from .heading_search import searched_start
            init, found = searched_start(log, config)
            if found is not None:
                note(found.note())
        else:
            from .initial import initial_state, log_from, start_time
            spec, t_start = start_time(case.init)
            if t_start is not None:
                log = log_from(log, t_start)
                note(f"--init {case.init}: the run starts at t = {log.imu.t[0]:.3f} s")
            with_bias = bool(config.estimate_bias) if config.estimate_bias is not None else False   # (bias_choice)
            init = initial_state(spec, case.log, log, config, with_bias)
        return log, source, None, init, config
    if case.init:
        raise SettingError("init", "not with the relative variant (it starts from the first support sole, its frame)")
    from .log_checks import check_specific_force
    from .logs import read_log
    from .relative import relative_case
    log = with_noise(read_log(case.log, groundtruth=False), case.noise)
    check_specific_force(log)
    if on_read is not None:
        on_read()
    if log.surface is not None or log.foot_velocity is not None or log.aruco is not None:
        note("--variant relative uses no surface.csv, foot_velocity.csv or camera: they are ignored")
    rel, frame, cfg, init = relative_case(log, replace(config, contacts=contact_policy(case.contacts, log)))
    note(f"estimates relative to the surface, in the frame of the {frame.foot} sole at "
         f"t = {frame.t0:.3f} s (origin at its point, heading along it; z: the surface normal)")
    return rel, None, frame, init, cfg


def warn_debounce(log, debounce_s: float) -> None:
    """A debounce shorter than the contact period delays every confirmed change by one sample; one longer
    than contact phases (a stance or a swing between two changes) never confirms them."""
    import numpy as np
    t = log.contacts.t
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if debounce_s > 0 and period > debounce_s:
        note(f"contacts.csv has one sample every {period:.3f} s, longer than --debounce {debounce_s:g} s: "
             "each contact change is confirmed one sample late; use --debounce 0 for event-rate contacts")
    phases = contact_phases_s(t, log.contacts.in_contact)
    phases = phases[phases >= PHASE_MIN_S]                  # (shorter ones are the flickers a debounce is for)
    short = phases[phases < debounce_s]
    if len(short):
        note(f"--debounce {debounce_s:g} s is longer than {len(short)} of contacts.csv's {len(phases)} stances and "
             f"swings (the shortest {short.min():.3f} s): their changes are never confirmed (the feet are taken as "
             "they were)")


PHASE_MIN_S = 0.1               # a stance or a swing at least this long (shorter: a flicker)


def contact_phases_s(t, in_contact):
    """The durations (s) of every foot's phases between two flag changes (the first and last phase, cut by
    the log's ends, left out)."""
    import numpy as np
    out = []
    for f in range(in_contact.shape[1]):
        change = np.flatnonzero(np.diff(in_contact[:, f].astype(np.int8))) + 1
        out.append(np.diff(t[change]))
    return np.concatenate(out) if out else np.zeros(0)


def report_stats(stats, camera) -> None:
    """Data faults the estimator handled (stats.FilterStats), one line on stderr (never hidden); the
    camera path's figures when it gave the v~d (sources.CameraSource)."""
    notes = stats.notes()
    if notes:
        note("; ".join(notes))
    if camera is not None:
        note(camera.note())
