//! The hardware bridge end to end on 127.0.0.1: the emulator (in-process on a thread, or the
//! built binary) against `truss run`, compared with the in-process `truss track`.
//!
//! Runs are time-scaled (device time = 2 × wall time), or in lockstep (device time advances
//! one period per poll, whatever the wall clock): every test stops by itself (the emulator
//! has an accept time-out and ends with its session, the run has a step limit).

#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command as Process, Stdio};
use std::sync::atomic::AtomicBool;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::Value;
use truss_ctl::cli::{self, Command};
use truss_ctl::hardware::{serve, serve_pty, EmulatorReport, HardwareError, PtyDevice};

/// Device seconds per wall second in these tests: slow enough that the wall-clock jitter of
/// a loaded machine (a few ms) stays a small fraction of the 0.5 s period.
const SCALE: &str = "2";

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("isotruss-hw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Start an in-process emulator with the given `truss emulate` options; returns its port.
fn emulator(options: &[&str]) -> (u16, JoinHandle<Result<EmulatorReport, HardwareError>>) {
    let (endpoint, handle) = emulator_on(Link::Tcp, options);
    let port = endpoint.rsplit(':').next().unwrap().parse().unwrap();
    (port, handle)
}

/// What an in-process emulator serves on.
#[derive(Clone, Copy, Debug)]
enum Link {
    Tcp,
    Pty,
}

/// Start an in-process emulator on `link`; returns the endpoint for `truss run --plant`.
fn emulator_on(
    link: Link,
    options: &[&str],
) -> (String, JoinHandle<Result<EmulatorReport, HardwareError>>) {
    emulator_at(link, SCALE, options)
}

/// [`emulator_on`] at time scale `scale`.
fn emulator_at(
    link: Link,
    scale: &str,
    options: &[&str],
) -> (String, JoinHandle<Result<EmulatorReport, HardwareError>>) {
    let mut argv = vec![
        "truss",
        "emulate",
        "--time-scale",
        scale,
        "--accept-timeout",
        "20",
    ];
    argv.extend_from_slice(options);
    let Command::Emulate(args) = cli::parse_from(argv).unwrap().command else {
        unreachable!()
    };
    let truss = args.common.truss.load().unwrap();
    let config = cli::emulator_config(&args, &truss).unwrap();
    static NEVER: AtomicBool = AtomicBool::new(false);
    match link {
        Link::Tcp => {
            let listener = TcpListener::bind("127.0.0.1:0").unwrap();
            let port = listener.local_addr().unwrap().port();
            let handle = std::thread::spawn(move || serve(&listener, &truss, &config, &NEVER));
            (format!("tcp:127.0.0.1:{port}"), handle)
        }
        Link::Pty => {
            let device = PtyDevice::open(None).unwrap();
            let endpoint = format!("serial:{}", device.path());
            let handle = std::thread::spawn(move || serve_pty(device, &truss, &config, &NEVER));
            (endpoint, handle)
        }
    }
}

/// `truss run --json` against `port` with the given options; the report or the error line.
fn run(port: u16, log: &Path, options: &[&str]) -> Result<Value, String> {
    run_on(&format!("tcp:127.0.0.1:{port}"), log, options)
}

/// `truss run --json --plant ENDPOINT` with the given options; the report or the error line.
fn run_on(plant: &str, log: &Path, options: &[&str]) -> Result<Value, String> {
    run_at(plant, SCALE, log, options)
}

/// [`run_on`] at time scale `scale`.
fn run_at(plant: &str, scale: &str, log: &Path, options: &[&str]) -> Result<Value, String> {
    let log = log.display().to_string();
    let mut argv = vec![
        "truss",
        "run",
        "--json",
        "--plant",
        plant,
        "--time-scale",
        scale,
        "--log",
        &log,
    ];
    argv.extend_from_slice(options);
    let Command::Run(args) = cli::parse_from(argv).unwrap().command else {
        unreachable!()
    };
    let never = AtomicBool::new(false);
    let mut out = Vec::new();
    cli::run_on_robot(&args, &mut out, &never).map_err(|e| e.to_string())?;
    Ok(serde_json::from_slice(&out).unwrap())
}

fn track(options: &[&str]) -> Value {
    let mut argv = vec!["truss", "track", "--json"];
    argv.extend_from_slice(options);
    let mut out = Vec::new();
    cli::execute(&cli::parse_from(argv).unwrap(), &mut out).unwrap();
    serde_json::from_slice(&out).unwrap()
}

/// An in-process run's periods from `truss track --out`: the true and the estimated target
/// after each period (m), and the square's corners in visiting order.
struct Periods {
    truth: Vec<[f64; 2]>,
    estimate: Vec<[f64; 2]>,
    corners: Vec<[f64; 2]>,
}

/// `truss track --json --out DIR` with the given options: the report and its periods.
fn track_with_periods(options: &[&str], dir: &Path) -> (Value, Periods) {
    let dir_s = dir.display().to_string();
    let report = track(&[options, &["--out", &dir_s]].concat());
    let rows = |file: &str| -> Vec<Vec<String>> {
        std::fs::read_to_string(dir.join(file))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect()
    };
    let num = |s: &str| s.parse::<f64>().unwrap();
    let periods = rows("track-periods.csv");
    let corners = rows("track.csv")
        .into_iter()
        .filter(|r| r[0] == "reference")
        .map(|r| [num(&r[3]), num(&r[4])])
        .collect();
    let pick = |c: usize| {
        periods
            .iter()
            .map(|r| [num(&r[c]), num(&r[c + 1])])
            .collect()
    };
    let p = Periods {
        truth: pick(1),
        estimate: pick(3),
        corners,
    };
    (report, p)
}

/// The first period after which the corner decision of the loop (goal reached when the
/// estimate is within `tolerance` of it) was closer than `knife` to going the other way: the
/// estimate's distance to the current corner within `knife` of the tolerance. `None` if no
/// decision was that close.
fn knife_edge(p: &Periods, tolerance: f64, knife: f64) -> Option<(usize, f64)> {
    let dist = |e: &[f64; 2], c: &[f64; 2]| ((e[0] - c[0]).powi(2) + (e[1] - c[1]).powi(2)).sqrt();
    let mut goal = 0;
    for (k, e) in p.estimate.iter().enumerate() {
        while goal < p.corners.len() {
            let d = dist(e, &p.corners[goal]);
            if (d - tolerance).abs() < knife {
                return Some((k, d));
            }
            if d > tolerance {
                break;
            }
            goal += 1;
        }
    }
    None
}

fn log_lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

/// Every period is logged once, in order, with a cause for every halt; returns the periods.
fn check_log(lines: &[Value], halted_steps: usize) -> Vec<&Value> {
    let steps: Vec<&Value> = lines.iter().filter(|l| l.get("event").is_none()).collect();
    for (k, s) in steps.iter().enumerate() {
        assert_eq!(
            s["step"].as_u64(),
            Some(k as u64),
            "periods logged in order"
        );
        if let Some(h) = s["halt"].as_object() {
            let cause = h["cause"].as_str().unwrap();
            assert!(
                ["missed-period", "solve-failed", "late-telemetry"].contains(&cause),
                "{cause}"
            );
            assert!(!h["detail"].as_str().unwrap().is_empty());
            assert!(
                s["setpoints"].as_array().unwrap().iter().all(|v| v == 0),
                "a halted period commands stop-all"
            );
        }
    }
    let halts = steps.iter().filter(|s| !s["halt"].is_null()).count();
    assert_eq!(halts, halted_steps, "every halt is in the log");
    steps
}

/// The Table I scenarios as (`track` options, `emulate` options, `run` options).
fn table_one() -> Vec<(
    &'static str,
    Vec<&'static str>,
    Vec<&'static str>,
    Vec<&'static str>,
)> {
    let open = vec!["--mode", "open"];
    let cat = |a: &[&'static str], b: &[&'static str]| [a, b].concat();
    vec![
        ("all on OL", open.clone(), vec![], open.clone()),
        ("all on CL", vec![], vec![], vec![]),
        (
            "R1 OL-U",
            cat(&open, &["--unaware", "--broken", "1"]),
            vec!["--broken", "1"],
            cat(&open, &["--unaware", "--broken", "1"]),
        ),
        (
            "R1 OL-A",
            cat(&open, &["--broken", "1"]),
            vec!["--broken", "1"],
            cat(&open, &["--broken", "1"]),
        ),
        (
            "R1 CL",
            vec!["--broken", "1"],
            vec!["--broken", "1"],
            vec!["--broken", "1"],
        ),
        (
            "R1,R4 OL-U",
            cat(&open, &["--unaware", "--broken", "1,4"]),
            vec!["--broken", "1,4"],
            cat(&open, &["--unaware", "--broken", "1,4"]),
        ),
        (
            "R1,R4 OL-A",
            cat(&open, &["--broken", "1,4"]),
            vec!["--broken", "1,4"],
            cat(&open, &["--broken", "1,4"]),
        ),
        (
            "R1,R4 CL",
            vec!["--broken", "1,4"],
            vec!["--broken", "1,4"],
            vec!["--broken", "1,4"],
        ),
        (
            "R6 66 % OL",
            cat(&open, &["--degrade", "6:0.66"]),
            vec!["--degrade", "6:0.66"],
            open.clone(),
        ),
        (
            "R6 66 % CL",
            vec!["--degrade", "6:0.66"],
            vec!["--degrade", "6:0.66"],
            vec![],
        ),
    ]
}

/// Time scale of the real-time Table I pairs (that of the other tests): what is left between
/// a run over the wire in real time and its in-process twin is the time the PC needs between
/// the poll and the new setpoints (the previous command stays in force meanwhile: a few ms of
/// wall clock, more on a loaded machine) and the jitter of the period, and their share of the
/// period grows with the time scale. Their bound is computed from the timing the run logged
/// ([`timing_error`]), so it holds at any scale. The lockstep pairs ignore the scale except for
/// their time-outs.
const TABLE_SCALE: &str = SCALE;

/// Largest relative RMSE difference between two transports in real time (the pty test).
const TCP_BOUND: f64 = 0.05;

/// A corner decision within this distance of the corner tolerance (one encoder count of the
/// emulator, 0.1 mm) can go either way between a run over the wire and its in-process twin.
const KNIFE_EDGE: f64 = 1e-4;

/// Largest distance between the true paths of an open-loop run in lockstep and its
/// in-process twin (m). Both estimators integrate the same ẋ*, so the paths part only by
/// the motion the int16 setpoints add: at most half a unit (5 µm/s) per roller for Δt, 2.5 µm
/// a period, of alternating sign as the command varies, so that over the ~85 periods of a
/// square they add up like a random walk of uniform steps, σ ≈ 2.5/√3 · √85 ≈ 13 µm per
/// roller (about 110 µm if every rounding went the same way), and the µm of the truth frames.
/// Measured: the signed sums reach 25 µm per roller, which the mechanism turns into 25–43 µm
/// of the target with every roller on and up to 87 µm with R1 broken (fewer rollers move
/// the target further per µm). Bound: 0.2 mm. An emulator that scaled setpoints by 1.001
/// (a third of the rounding's own resolution at these speeds) parts the paths by 0.35 mm.
const OPEN_PATH_BOUND: f64 = 2e-4;

/// Largest distance between the true paths of a closed-loop run in lockstep and its
/// in-process twin (m). The estimators read the encoders: where the two robots' rollers, a
/// few µm apart (above), straddle a count boundary, a reading differs by one count (0.1 mm),
/// the estimate moves by about that much and the loop follows it for a period or two.
/// Measured: 63–241 µm (a few rollers flipping at once). Bound: five counts, 0.5 mm, a tenth
/// of the corner tolerance.
const CLOSED_PATH_BOUND: f64 = 5e-4;

/// Seeds of the simulated robot per scenario: each seed's run over TCP is compared with the
/// in-process run of the same seed.
const SEEDS: [&str; 3] = ["1", "2", "3"];

/// One Table I scenario and seed over TCP, and its in-process twin.
struct Pair {
    name: &'static str,
    seed: &'static str,
    got: Value,
    report: EmulatorReport,
    log: PathBuf,
    want: Value,
    periods: Periods,
}

/// Run Table I scenario `name` (options `t` for `track`, `e` for `emulate`, `r` for `run`)
/// with `seed` over TCP, in lockstep or in real time at [`TABLE_SCALE`], and its in-process
/// twin. Both sides keep the same clearance (on by default in `truss run`).
fn table_pair(
    tag: &str,
    (name, t, e, r): (&'static str, Vec<&str>, Vec<&str>, Vec<&str>),
    seed: &'static str,
    lockstep: bool,
) -> Pair {
    let clearance = ["--clearance", "0.05"];
    // In lockstep the wall clock plays no part: the link time-out only guards against a dead
    // emulator, and is long so that a starved thread on a loaded machine is not taken for one.
    let (e_lock, r_lock): (&[&str], &[&str]) = if lockstep {
        (&["--lockstep"], &["--lockstep", "--link-timeout", "30"])
    } else {
        (&[], &[])
    };
    let e = [e.as_slice(), &["--seed", seed], e_lock].concat();
    let r = [r.as_slice(), &clearance, r_lock].concat();
    let t = [t.as_slice(), &clearance, &["--seed", seed]].concat();
    let (endpoint, em) = emulator_at(Link::Tcp, TABLE_SCALE, &e);
    let log = tmp(&format!("table-{tag}.jsonl"));
    let got = run_at(&endpoint, TABLE_SCALE, &log, &r);
    let report = em.join().unwrap().unwrap();
    let got = got.unwrap_or_else(|e| panic!("{name} seed {seed}: {e}"));
    let (want, periods) = track_with_periods(&t, &tmp(&format!("track-{tag}")));
    Pair {
        name,
        seed,
        got,
        report,
        log,
        want,
        periods,
    }
}

/// What every Table I run over the wire must show, whatever its timing.
fn check_pair(p: &Pair) {
    let (name, got) = (p.name, &p.got);
    assert_eq!(got["rmse_source"], "truth");
    assert_eq!(got["completed"], p.want["completed"], "{name}");
    for key in [
        "rmse_mm",
        "endpoint_mm",
        "steps",
        "halted_steps",
        "barrier_min",
        "link",
    ] {
        assert!(got.get(key).is_some(), "{name}: --json lacks {key}");
    }
    assert_eq!(got["link"]["corrupt"], 0, "{name}: a clean link");
    // The client ends the session: an orderly close, or a reset when its socket still held
    // unread telemetry as it closed (a race on a loaded machine; the run completed).
    assert!(
        p.report.ended.contains("closed") || p.report.ended.contains("reset"),
        "{name}: {}",
        p.report.ended
    );
    check_log(
        &log_lines(&p.log),
        got["halted_steps"].as_u64().unwrap() as usize,
    );
}

/// The true target after each period of a run over the wire, and the corner it was heading
/// for in each period, from its log.
fn logged_truth(log: &Path) -> (Vec<[f64; 2]>, Vec<usize>) {
    log_lines(log)
        .iter()
        .filter(|l| l.get("event").is_none())
        .map(|s| {
            let v = &s["true_target_m"];
            (
                [v[0].as_f64().unwrap(), v[1].as_f64().unwrap()],
                s["goal"].as_u64().unwrap() as usize,
            )
        })
        .unzip()
}

/// The estimated target after each period of a run over the wire, from its log.
fn logged_estimate(log: &Path) -> Vec<[f64; 2]> {
    log_lines(log)
        .iter()
        .filter(|l| l.get("event").is_none())
        .map(|s| {
            let v = &s["estimate_target_m"];
            [v[0].as_f64().unwrap(), v[1].as_f64().unwrap()]
        })
        .collect()
}

/// The corner an in-process run was heading for in each period: the corners its estimate
/// had reached (within `tolerance`) before the period began. None are reached at the start.
fn goals_of(p: &Periods, tolerance: f64) -> Vec<usize> {
    let dist = |e: &[f64; 2], c: &[f64; 2]| ((e[0] - c[0]).powi(2) + (e[1] - c[1]).powi(2)).sqrt();
    let mut goal = 0;
    let mut goals = vec![0];
    for e in &p.estimate[..p.estimate.len().saturating_sub(1)] {
        while goal < p.corners.len() && dist(e, &p.corners[goal]) <= tolerance {
            goal += 1;
        }
        goals.push(goal);
    }
    goals
}

/// Largest distance between two paths over the periods both have (m).
fn path_apart(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
        .fold(0.0, f64::max)
}

/// The RMS distance between two paths from period `from` on (m).
fn rms_apart(a: &[[f64; 2]], b: &[[f64; 2]], from: usize) -> f64 {
    let n = a.len().min(b.len());
    let sum: f64 = a[from..n]
        .iter()
        .zip(&b[from..n])
        .map(|(p, q)| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
        .sum();
    (sum / (n - from) as f64).sqrt()
}

/// Largest relative RMSE difference between a real-time run over TCP and its in-process
/// twin: a sanity bound, not a derived one (the real-time difference has none). Measured:
/// up to 1.4 % on an idle machine, 3.3 % with two busy processes beside the test, 5.7 % in CI
/// with thirty real-time loops at once on two cores; a loop that commanded the wrong rollers
/// or an estimator that did not track the commands would be far beyond it.
const RT_RMSE_BOUND: f64 = 0.2;

/// What the wall clock added to the motion of each period of a run over the wire, mapped to
/// the target (m). In period k the previous command ran for the gap g_k between the poll and
/// the new setpoints, and the period lasted T_k (the interval between its two samples)
/// instead of Δt, so that roller i moved by e_ki = (u_{k−1,i} − u_{k,i}) g_k + u_{k,i} (T_k − Δt)
/// more than in process (g_k = `interval_s` − `applied_s`, T_k = `interval_s`, u from
/// `command_mps` in the log). To first order that moves the target by J_t e_k (J_t the task
/// Jacobian at the period's estimated pose): returns |J_t e_k| per period, and the largest
/// gap (s).
fn timing_error(log: &Path, dt: f64) -> (Vec<f64>, f64) {
    let truss = truss_model::testbed_2d();
    let lines = log_lines(log);
    let mut errors = Vec::new();
    let mut worst_gap: f64 = 0.0;
    let mut previous: Vec<f64> = Vec::new();
    let numbers = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    for s in lines.iter().filter(|l| l.get("event").is_none()) {
        let (applied, interval) = (f(s, "applied_s"), f(s, "interval_s"));
        let gap = interval - applied;
        worst_gap = worst_gap.max(gap);
        let u = numbers(&s["command_mps"]);
        let x = nalgebra::DVector::from_vec(numbers(&s["estimate_m"]));
        let j = truss.jacobian(&x).unwrap();
        let jt = truss.task_jacobian(&j.matrix);
        previous.resize(u.len(), 0.0);
        let e = nalgebra::DVector::from_iterator(
            u.len(),
            u.iter()
                .zip(&previous)
                .map(|(now, before)| (before - now) * gap + now * (interval - dt)),
        );
        errors.push((&jt * e).norm());
        previous = u;
    }
    (errors, worst_gap)
}

#[test]
fn the_real_time_loop_over_tcp_stays_near_track_on_two_table_one_scenarios() {
    // The wall clock in charge (device time = TABLE_SCALE × wall time): the PC's time between
    // the poll and the new setpoints is spent under the previous command, a period lasts what
    // the scheduler gives it, and on a loaded machine a poll's answer can miss the poll
    // time-out (the period then reads the previous sample). None of this has a bound: it
    // grows with the load (gaps of 20–40 ms and target motions of 1.5 mm per period with two
    // busy processes beside the test). So this test asserts what holds at any load (the run
    // completes as its twin does, a clean link, a consistent log) and an RMSE within
    // RT_RMSE_BOUND of the twin, which only gross breakage exceeds; it reports the timing
    // (largest gap, largest target motion a period's timing caused, timing_error) and how far
    // the paths and the estimates' errors parted. The comparison with `track` proper is the
    // lockstep test's.
    // Two pairs: all rollers on, open loop seed 1 and closed loop seed 2.
    let table = table_one();
    let jobs: Vec<_> = [(0, "1"), (1, "2")]
        .into_iter()
        .map(|(k, seed)| {
            let s = table[k].clone();
            std::thread::spawn(move || table_pair(&format!("realtime-{k}-{seed}"), s, seed, false))
        })
        .collect();
    let tolerance = truss_ctl::control::tracking::TrackConfig::default().corner_tolerance;
    for j in jobs {
        let p = j.join().unwrap();
        check_pair(&p);
        let (name, seed) = (p.name, p.seed);
        let (path, goals) = logged_truth(&p.log);
        let estimate = logged_estimate(&p.log);
        let (errors, gap) = timing_error(&p.log, 0.5);
        // The periods of both runs up to the first corner decision that went the other way
        // (the paths part by a period after it).
        let n = path.len().min(p.periods.truth.len());
        let twin_goals = goals_of(&p.periods, tolerance);
        let compared = (0..n).find(|&k| goals[k] != twin_goals[k]).unwrap_or(n);
        let dist =
            |a: &[f64; 2], b: &[f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        let (mut apart, mut drift): (f64, f64) = (0.0, 0.0);
        for k in 0..compared {
            apart = apart.max(dist(&path[k], &p.periods.truth[k]));
            let err = |e: &[f64; 2], t: &[f64; 2]| [e[0] - t[0], e[1] - t[1]];
            drift = drift.max(dist(
                &err(&estimate[k], &path[k]),
                &err(&p.periods.estimate[k], &p.periods.truth[k]),
            ));
        }
        let (tcp, local) = (f(&p.got, "rmse_mm"), f(&p.want, "rmse_mm"));
        eprintln!(
            "real time {name} seed {seed}: RMSE TCP {tcp:.4} mm, in process {local:.4} mm ({:.2} %); {compared} of {n} periods compared: paths ≤ {:.1} µm apart (largest gap {:.2} ms, largest period timing error {:.1} µm), estimate errors ≤ {:.1} µm apart",
            (tcp / local - 1.0).abs() * 100.0,
            apart * 1e6,
            gap * 1e3,
            errors.iter().copied().fold(0.0, f64::max) * 1e6,
            drift * 1e6,
        );
        assert!(
            (tcp / local - 1.0).abs() <= RT_RMSE_BOUND,
            "{name} seed {seed}: RMSE {tcp} mm in real time, {local} mm in process"
        );
    }
}

#[test]
fn the_loop_over_tcp_in_lockstep_reproduces_track_on_the_table_one_scenarios() {
    // Lockstep: the emulated robot advances exactly one period per poll, so the run over the
    // wire is the in-process run of the same seed up to the wire's rounding, however loaded
    // the machine. The runs do not sleep: a few workers take the pairs in turn.
    let jobs: Vec<_> = table_one()
        .into_iter()
        .enumerate()
        .flat_map(|(k, s)| SEEDS.map(|seed| (k, s.clone(), seed)))
        .collect();
    let jobs = std::sync::Mutex::new(jobs.into_iter());
    let pairs = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| loop {
                let Some((k, s, seed)) = jobs.lock().unwrap().next() else {
                    break;
                };
                let p = table_pair(&format!("lockstep-{k}-{seed}"), s, seed, true);
                pairs.lock().unwrap().push(p);
            });
        }
    });
    let pairs = pairs.into_inner().unwrap();
    assert_eq!(pairs.len(), 30);
    let tolerance = truss_ctl::control::tracking::TrackConfig::default().corner_tolerance;
    let dt = 0.5;
    let mut report = String::new();
    let mut knife_edges = Vec::new();
    for p in &pairs {
        check_pair(p);
        let (name, seed) = (p.name, p.seed);
        let steps = p.got["steps"].as_u64().unwrap() as usize;
        let halted = p.got["halted_steps"].as_u64().unwrap();
        // Lockstep itself: one setpoint frame per period that was not halted (none repeated),
        // and the device clock advanced by exactly one period per poll.
        assert_eq!(
            p.report.setpoints,
            steps as u64 - halted,
            "{name} seed {seed}"
        );
        assert!(
            (p.report.time_s - steps as f64 * dt).abs() < 1e-9,
            "{name} seed {seed}: device clock {} s after {steps} periods",
            p.report.time_s
        );
        let (tcp, local) = (f(&p.got, "rmse_mm"), f(&p.want, "rmse_mm"));
        let (path, goals) = logged_truth(&p.log);
        let knife = knife_edge(&p.periods, tolerance, KNIFE_EDGE);
        let open = p.name.contains("OL");
        let bound = if open {
            OPEN_PATH_BOUND
        } else {
            CLOSED_PATH_BOUND
        };
        // Up to a knife-edge decision (all of the run without one) the paths agree.
        let compared = knife.map_or(path.len().max(p.periods.truth.len()), |(k, _)| k + 1);
        assert!(
            path.len() >= compared && p.periods.truth.len() >= compared,
            "{name} seed {seed}: {} periods over TCP, {} in process",
            path.len(),
            p.periods.truth.len()
        );
        let apart = path_apart(&path[..compared], &p.periods.truth[..compared]);
        assert!(
            apart <= bound,
            "{name} seed {seed}: the paths are {:.1} µm apart (bound {:.0} µm)",
            apart * 1e6,
            bound * 1e6
        );
        report += &format!(
            "{name} seed {seed}: TCP {tcp:.4} mm, in process {local:.4} mm, paths ≤ {:.1} µm apart",
            apart * 1e6
        );
        if let Some((period, distance)) = knife {
            knife_edges.push(format!("{name} seed {seed}"));
            report += &format!(
                " up to a knife edge after period {period} ({:.3} mm from the corner)",
                distance * 1e3
            );
        } else {
            // The same corner decisions, so the same periods are scored: the distance to the
            // square is 1-Lipschitz, and by the triangle inequality in ℓ² the two RMSEs differ
            // by at most the RMS distance between the paths over the scored periods.
            assert_eq!(p.got["steps"], p.want["steps"], "{name} seed {seed}");
            assert_eq!(p.got["halted_steps"], p.want["halted_steps"]);
            assert_eq!(goals, goals_of(&p.periods, tolerance), "{name} seed {seed}");
            // RMSEs are scored from the period in which the first corner was reached.
            let from = goals.iter().position(|&g| g > 0).unwrap();
            let rms = rms_apart(&path, &p.periods.truth, from);
            // 1e-6 mm: the in-process path is read back from CSV with 9 decimals (m).
            assert!(
                (tcp - local).abs() <= rms * 1e3 + 1e-6,
                "{name} seed {seed}: RMSE {tcp} mm against {local} mm, paths {rms:.2e} m apart (RMS)"
            );
            report += &format!(" ({:.1} µm RMS)", rms * 1e6);
        }
        report += "\n";
    }
    eprintln!("knife edges {knife_edges:?}:\n{report}");
    // Knife edges are rare, or the comparison would say little.
    assert!(knife_edges.len() <= 3, "{knife_edges:?}");
}

#[test]
fn lockstep_misuse_is_a_one_line_error() {
    // Faults that need real time are refused before a port is bound.
    for (fault, value) in [
        ("--loss", "0.1"),
        ("--corrupt", "0.01"),
        ("--latency", "0.05"),
    ] {
        let argv = [
            "truss",
            "emulate",
            "--listen",
            "127.0.0.1:0",
            "--lockstep",
            fault,
            value,
        ];
        let e = cli::execute(&cli::parse_from(argv).unwrap(), &mut Vec::new()).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("lockstep") && msg.contains(&fault[2..]) && !msg.contains('\n'),
            "{fault}: {msg}"
        );
    }
    for rate in ["0", "-2", "inf"] {
        let argv = ["truss", "emulate", "--lockstep", "--rate", rate];
        let e = cli::execute(&cli::parse_from(argv).unwrap(), &mut Vec::new()).unwrap_err();
        assert!(e.to_string().contains("--rate"), "{rate}: {e}");
    }
    assert!(
        cli::parse_from(["truss", "emulate", "--rate", "2"]).is_err(),
        "--rate needs --lockstep"
    );
    // A run in lockstep against an emulator in real time: the device clock is not the
    // period clock, and the run says so in one line (after stop-all) instead of running.
    let (port, em) = emulator(&[]);
    let log = tmp("lockstep-mismatch.jsonl");
    let err = run(port, &log, &["--lockstep"]).unwrap_err();
    em.join().unwrap().unwrap();
    assert!(
        err.contains("lockstep") && err.contains("device clock") && !err.contains('\n'),
        "{err}"
    );
    // The same in lockstep at another rate: the first period's answer is a period off.
    let (port, em) = emulator(&["--lockstep", "--rate", "4"]);
    let err = run(port, &log, &["--lockstep"]).unwrap_err();
    em.join().unwrap().unwrap();
    assert!(err.contains("period clock at 500 ms"), "{err}");
}

#[test]
fn a_lossy_corrupting_link_completes_with_every_halt_explained() {
    let clean = std::thread::spawn(|| {
        let (port, em) = emulator(&[]);
        let r = run(port, &tmp("clean.jsonl"), &[]).unwrap();
        em.join().unwrap().unwrap();
        r
    });
    let (port, em) = emulator(&["--loss", "0.1", "--corrupt", "0.01", "--fault-seed", "7"]);
    let log = tmp("lossy.jsonl");
    let got = run(port, &log, &[]).unwrap();
    let report = em.join().unwrap().unwrap();
    let clean = clean.join().unwrap();
    assert_eq!(got["completed"], true, "{got}");
    assert!(
        f(&got, "rmse_mm") <= 2.0 * f(&clean, "rmse_mm"),
        "lossy {} mm, clean {} mm",
        got["rmse_mm"],
        clean["rmse_mm"]
    );
    // The faults did happen, and the PC's reader saw them: corrupted frames counted and
    // dropped, lost ones as sequence gaps.
    assert!(report.dropped_out > 0 && report.corrupted_out > 0);
    assert!(report.dropped_in > 0);
    let link = &got["link"];
    assert!(link["corrupt"].as_u64().unwrap() > 0, "{link}");
    assert!(
        link["seq_gaps"].as_u64().unwrap() >= report.dropped_out / 2,
        "{link}"
    );
    let lines = log_lines(&log);
    check_log(&lines, got["halted_steps"].as_u64().unwrap() as usize);
    let halts = got["halts"].as_array().unwrap();
    assert_eq!(halts.len(), got["halted_steps"].as_u64().unwrap() as usize);
    assert!(halts
        .iter()
        .all(|h| h["cause"].is_string() && h["detail"].is_string()));
}

#[test]
fn a_stalled_roller_is_declared_failed_and_the_run_completes() {
    let (port, em) = emulator(&["--stall", "1:10"]);
    let log = tmp("stall.jsonl");
    let got = run(port, &log, &[]).unwrap();
    em.join().unwrap().unwrap();
    assert_eq!(got["completed"], true, "{got}");
    let d = got["detections"].as_array().unwrap();
    assert_eq!(d.len(), 1, "{got}");
    assert_eq!(d[0]["roller"], "R1");
    assert!(f(&d[0], "time_s") >= 10.0, "not before the stall: {}", d[0]);
    let lines = log_lines(&log);
    let steps = check_log(&lines, got["halted_steps"].as_u64().unwrap() as usize);
    // From the period after its detection R1 is in A_broken: never commanded again.
    let k = d[0]["period"].as_u64().unwrap() as usize;
    for s in &steps[k + 2..] {
        let u = s["command_mps"][0].as_f64().unwrap();
        assert!(u.abs() < 1e-9, "step {}: R1 commanded {u} m/s", s["step"]);
    }
}

#[test]
fn a_silent_roller_halts_for_late_telemetry_then_is_failed() {
    let (port, em) = emulator(&["--silent", "1:10"]);
    let log = tmp("silent.jsonl");
    let got = run(port, &log, &[]).unwrap();
    em.join().unwrap().unwrap();
    assert_eq!(got["completed"], true, "{got}");
    let d = got["detections"].as_array().unwrap();
    assert_eq!(d.len(), 1, "{got}");
    assert_eq!(d[0]["roller"], "R1");
    let halts = got["halts"].as_array().unwrap();
    assert!(
        !halts.is_empty() && halts.iter().all(|h| h["cause"] == "late-telemetry"),
        "{got}"
    );
    check_log(&log_lines(&log), halts.len());
}

#[test]
fn a_solve_that_misses_its_budget_halts_and_the_robot_stays_put() {
    // A budget no solve can meet: every period is a missed-period halt (stop-all), and the
    // loop gives up after 20 in a row.
    let (port, em) = emulator(&[]);
    let log = tmp("budget.jsonl");
    let got = run(port, &log, &["--solve-budget", "1e-9"]).unwrap();
    em.join().unwrap().unwrap();
    assert_eq!(got["steps"], 20);
    assert_eq!(got["halted_steps"], 20);
    assert!(got["halts"]
        .as_array()
        .unwrap()
        .iter()
        .all(|h| h["cause"] == "missed-period"));
    let lines = log_lines(&log);
    let steps = check_log(&lines, 20);
    let first = &steps[0]["true_target_m"];
    let last = &steps[19]["true_target_m"];
    for i in 0..2 {
        let moved = (first[i].as_f64().unwrap() - last[i].as_f64().unwrap()).abs();
        assert!(moved < 1e-6, "the robot moved {moved} m while stopped");
    }
}

#[test]
fn a_disconnect_mid_run_stops_and_fails_within_two_periods() {
    let (port, em) = emulator(&["--disconnect-at", "8"]);
    let log = tmp("disconnect.jsonl");
    let err = run(port, &log, &[]).unwrap_err();
    em.join().unwrap().unwrap();
    assert!(!err.contains('\n') && err.contains("closed"), "{err}");
    let lines = log_lines(&log);
    let last = lines.last().unwrap();
    assert_eq!(last["event"], "error", "{last}");
    let steps = check_log(&lines, 0);
    let t_last = f(steps.last().unwrap(), "t_s");
    let t_err = f(last, "t_s");
    assert!(
        t_err - t_last <= 2.0 * 0.5,
        "error {t_err} s after the last step {t_last} s"
    );
    // The device clock of the run started after the handshake, a little after the emulator's.
    assert!(t_err <= 8.0 + 2.0 * 0.5, "error at {t_err} s");
}

/// Wait until `path` holds at least `n` lines (or give up after 30 s).
fn wait_for_lines(path: &Path, n: usize) {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        if std::fs::read_to_string(path).is_ok_and(|s| s.lines().count() >= n) {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("{} never reached {n} lines", path.display());
}

#[test]
fn the_emulator_process_killed_mid_run_makes_run_stop_and_exit_non_zero() {
    let bin = env!("CARGO_BIN_EXE_truss");
    let mut emu = Process::new(bin)
        .args([
            "emulate",
            "--listen",
            "127.0.0.1:0",
            "--time-scale",
            SCALE,
            "--accept-timeout",
            "20",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(emu.stderr.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap()
        .to_string();
    let log = tmp("killed.jsonl");
    let run = Process::new(bin)
        .args([
            "run",
            "--plant",
            &format!("tcp:{addr}"),
            "--time-scale",
            SCALE,
            "--log",
        ])
        .arg(&log)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_lines(&log, 10);
    emu.kill().unwrap();
    emu.wait().unwrap();
    let out = run.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    let lines = log_lines(&log);
    let last = lines.last().unwrap();
    assert_eq!(last["event"], "error", "{last}");
    let steps = check_log(&lines, 0);
    assert!(steps.len() >= 10);
    assert!(
        f(last, "t_s") - f(steps.last().unwrap(), "t_s") <= 2.0 * 0.5,
        "{last}"
    );
}

#[test]
fn bad_endpoints_and_maps_are_one_line_errors() {
    let log = tmp("bad.jsonl");
    let log = log.display().to_string();
    for (plant, want) in [
        ("udp:1.2.3.4:5", "expected tcp:HOST:PORT"),
        ("tcp:localhost", "expected tcp:HOST:PORT"),
        ("serial:/nonexistent/tty@9600", "/nonexistent/tty"),
        // Not a terminal: the serial port refuses it (no termios error is tolerated).
        ("serial:/dev/null", "/dev/null"),
    ] {
        let argv = ["truss", "run", "--plant", plant, "--log", &log];
        let e = cli::execute(&cli::parse_from(argv).unwrap(), &mut Vec::new()).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(want) && !msg.contains('\n'), "{plant}: {msg}");
    }
    let map = tmp("bad-map.toml");
    std::fs::write(&map, "[[roller]]\nroller = 9\naddress = 1\n").unwrap();
    let (port, em) = emulator(&[]);
    let plant = format!("tcp:127.0.0.1:{port}");
    let argv = [
        "truss",
        "run",
        "--plant",
        &plant,
        "--log",
        &log,
        "--time-scale",
        SCALE,
    ];
    let mut argv: Vec<&str> = argv.to_vec();
    let map_s = map.display().to_string();
    argv.extend(["--map", &map_s]);
    let e = cli::execute(&cli::parse_from(argv).unwrap(), &mut Vec::new()).unwrap_err();
    assert!(e.to_string().contains("roller 9 does not exist"), "{e}");
    em.join().unwrap().unwrap();
}

/// A child process killed when dropped, so that no test path leaves one behind.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Start `truss emulate --pty` (the built binary) with `options`; returns the process and
/// the first line it printed on stderr.
#[cfg(unix)]
fn pty_emulator_process(options: &[&str]) -> (Child, String) {
    let mut child = Child(
        Process::new(env!("CARGO_BIN_EXE_truss"))
            .args(["emulate", "--pty", "--time-scale", SCALE])
            .args(options)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut line = String::new();
    BufReader::new(child.0.stderr.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    (child, line.trim().to_string())
}

#[cfg(unix)]
#[test]
fn the_pty_emulator_announces_its_slave_links_it_and_removes_the_link() {
    let link = tmp("announce-link");
    let link_s = link.display().to_string();
    // No client: the session ends at the accept time-out, an error, and the link goes.
    let (mut emu, line) =
        pty_emulator_process(&["--json", "--link", &link_s, "--accept-timeout", "1"]);
    let announced: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("{line}: {e}"));
    let path = announced["pty"].as_str().unwrap().to_string();
    assert!(path.starts_with("/dev/"), "{announced}");
    assert_eq!(announced["listening"], format!("serial:{path}"));
    assert_eq!(announced["link"], link_s.as_str());
    assert_eq!(std::fs::read_link(&link).unwrap(), Path::new(&path));
    let status = emu.0.wait().unwrap();
    assert!(!status.success());
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "the link outlived the emulator"
    );
    // A regular file in the link's place is not replaced: a one-line error, before serving.
    let file = tmp("not-a-link");
    std::fs::write(&file, "keep me").unwrap();
    let out = Process::new(env!("CARGO_BIN_EXE_truss"))
        .args(["emulate", "--pty", "--link"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("not a symlink"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
}

#[cfg(unix)]
#[test]
fn the_loop_over_a_pty_gives_the_rmse_of_the_loop_over_tcp() {
    // All rollers on, open and closed loop: the serial transport on a pty against the TCP
    // transport, the same emulator behind both; the bound is the TCP test's against `track`.
    let clearance = ["--clearance", "0.05"];
    let mut jobs = Vec::new();
    for (k, mode) in ["open", "closed"].into_iter().enumerate() {
        for link in [Link::Pty, Link::Tcp] {
            jobs.push(std::thread::spawn(move || {
                let (endpoint, em) = emulator_on(link, &["--seed", "1"]);
                let log = tmp(&format!("pty-vs-tcp-{k}-{link:?}.jsonl"));
                let got = run_on(
                    &endpoint,
                    &log,
                    &[&["--mode", mode][..], &clearance].concat(),
                );
                let report = em.join().unwrap().unwrap();
                (mode, link, got, report, log)
            }));
        }
    }
    let mut rmse = Vec::new();
    for job in jobs {
        let (mode, link, got, report, log) = job.join().unwrap();
        let got = got.unwrap_or_else(|e| panic!("{mode} over {link:?}: {e}"));
        assert_eq!(got["completed"], true, "{mode} over {link:?}: {got}");
        assert_eq!(got["link"]["corrupt"], 0, "{got}");
        assert_eq!(got["link"]["seq_gaps"], 0, "{got}");
        let plant = got["plant"].as_str().unwrap();
        match link {
            Link::Pty => assert!(plant.starts_with("serial:/dev/"), "{plant}"),
            Link::Tcp => assert!(plant.starts_with("tcp:"), "{plant}"),
        }
        assert!(report.ended.contains("closed"), "{}", report.ended);
        check_log(
            &log_lines(&log),
            got["halted_steps"].as_u64().unwrap() as usize,
        );
        rmse.push((mode, f(&got, "rmse_mm")));
    }
    for pair in rmse.chunks(2) {
        let (mode, pty) = pair[0];
        let tcp = pair[1].1;
        eprintln!("{mode} loop: pty {pty:.3} mm, TCP {tcp:.3} mm");
        assert!(
            (pty / tcp - 1.0).abs() <= TCP_BOUND,
            "{mode} loop: pty {pty} mm, TCP {tcp} mm"
        );
    }
}

#[cfg(unix)]
#[test]
fn the_pty_emulator_killed_mid_run_makes_run_stop_and_exit_non_zero() {
    let link = tmp("killed-link");
    let link_s = link.display().to_string();
    let (mut emu, line) = pty_emulator_process(&["--link", &link_s, "--accept-timeout", "20"]);
    let path = line.strip_prefix("listening on ").unwrap().to_string();
    assert_eq!(std::fs::read_link(&link).unwrap(), Path::new(&path));
    let log = tmp("killed-pty.jsonl");
    let run = Child(
        Process::new(env!("CARGO_BIN_EXE_truss"))
            .args([
                "run",
                "--plant",
                &format!("serial:{link_s}"),
                "--time-scale",
                SCALE,
                "--log",
            ])
            .arg(&log)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    wait_for_lines(&log, 10);
    emu.0.kill().unwrap();
    emu.0.wait().unwrap();
    let mut run = run;
    let start = Instant::now();
    let status = loop {
        if let Some(s) = run.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "run did not stop"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    assert_eq!(status.code(), Some(2));
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut run.0.stderr.take().unwrap(), &mut stderr).unwrap();
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains("closed"),
        "{stderr}"
    );
    let lines = log_lines(&log);
    let last = lines.last().unwrap();
    assert_eq!(last["event"], "error", "{last}");
    let steps = check_log(&lines, 0);
    assert!(steps.len() >= 10);
    assert!(
        f(last, "t_s") - f(steps.last().unwrap(), "t_s") <= 2.0 * 0.5,
        "{last}"
    );
    let _ = std::fs::remove_file(&link);
}
