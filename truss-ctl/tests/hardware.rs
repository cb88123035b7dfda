//! The hardware bridge end to end on 127.0.0.1: the emulator (in-process on a thread, or the
//! built binary) against `truss run`, compared with the in-process `truss track`.
//!
//! Runs are time-scaled (device time = 2 × wall time): every test stops by itself (the
//! emulator has an accept time-out and ends with its session, the run has a step limit).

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

/// Time scale of the Table I comparison: what is left between a run over the wire and its
/// in-process twin is the time the PC needs between the poll and the new setpoints (the
/// previous command stays in force meanwhile: a few ms of wall clock, more on a loaded
/// machine), and its share of the period grows with the time scale.
const TABLE_SCALE: &str = "1";

/// Largest relative RMSE difference between two transports, or a transport and `track`.
const TCP_BOUND: f64 = 0.05;

/// A corner decision within this distance of the corner tolerance (one encoder count of the
/// emulator, 0.1 mm) can go either way between a run over the wire and its in-process twin.
const KNIFE_EDGE: f64 = 1e-4;

/// Largest distance between the true paths of a run over the wire and its in-process twin
/// before a knife-edge decision (m): 1 mm, a fifth of the corner tolerance.
const PATH_BOUND: f64 = 1e-3;

/// Seeds of the simulated robot per scenario: each seed's run over TCP is compared with the
/// in-process run of the same seed.
const SEEDS: [&str; 3] = ["1", "2", "3"];

#[test]
fn the_loop_over_tcp_reproduces_track_on_the_table_one_scenarios() {
    // Every scenario and seed at once: each run sleeps most of its period. Device time runs
    // at TABLE_SCALE × wall time here (see there). Both sides keep the same clearance (on by
    // default in `truss run`).
    let clearance = ["--clearance", "0.05"];
    let mut jobs = Vec::new();
    for (k, (name, t, e, r)) in table_one().into_iter().enumerate() {
        for seed in SEEDS {
            let (e, r, t) = (
                [e.as_slice(), &["--seed", seed]].concat(),
                [r.as_slice(), &clearance].concat(),
                [t.as_slice(), &clearance, &["--seed", seed]].concat(),
            );
            jobs.push(std::thread::spawn(move || {
                let (endpoint, em) = emulator_at(Link::Tcp, TABLE_SCALE, &e);
                let log = tmp(&format!("table-{k}-{seed}.jsonl"));
                let got = run_at(&endpoint, TABLE_SCALE, &log, &r);
                let report = em.join().unwrap().unwrap();
                (name, seed, t, got, report, log)
            }));
        }
    }
    let finished: Vec<_> = jobs.into_iter().map(|j| j.join().unwrap()).collect();
    let mut results: Vec<(&str, &str, f64, f64, Option<(usize, f64)>)> = Vec::new();
    let tolerance = truss_ctl::control::tracking::TrackConfig::default().corner_tolerance;
    for (k, (name, seed, t, got, report, log)) in finished.into_iter().enumerate() {
        let got = got.unwrap_or_else(|e| panic!("{name}: {e}"));
        let (want, periods) = track_with_periods(&t, &tmp(&format!("track-{k}")));
        let knife = knife_edge(&periods, tolerance, KNIFE_EDGE);
        assert_eq!(got["rmse_source"], "truth");
        assert_eq!(got["completed"], want["completed"], "{name}");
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
            report.ended.contains("closed") || report.ended.contains("reset"),
            "{name}: {}",
            report.ended
        );
        check_log(
            &log_lines(&log),
            got["halted_steps"].as_u64().unwrap() as usize,
        );
        if let Some((period, _)) = knife {
            // A corner decision this close may go either way over the wire: up to it the
            // two runs must trace the same path; after it they may part by a period.
            let lines = log_lines(&log);
            let steps: Vec<&Value> = lines.iter().filter(|l| l.get("event").is_none()).collect();
            for (j, want) in periods.truth.iter().enumerate().take(period + 1) {
                let got = &steps[j]["true_target_m"];
                let apart = ((got[0].as_f64().unwrap() - want[0]).powi(2)
                    + (got[1].as_f64().unwrap() - want[1]).powi(2))
                .sqrt();
                assert!(
                    apart < PATH_BOUND,
                    "{name} seed {seed}, period {j}: the paths are {apart:.2e} m apart"
                );
            }
        }
        results.push((name, seed, f(&got, "rmse_mm"), f(&want, "rmse_mm"), knife));
    }
    // The emulator draws the encoder noise of the in-process plant of the same seed
    // (hardware/encoders.rs), so each run is compared with its own twin: what is left is the
    // wire's rounding (int16 setpoints, integer counts) and the wall clock's timing. A run
    // whose corner decision was on a knife edge is compared by its path up to that decision
    // (above) instead of its RMSE, which depends on the side the decision fell on.
    let mut report = String::new();
    let mut worst: (f64, &str, &str) = (0.0, "", "");
    let mut beyond = Vec::new();
    let mut knife_edges = Vec::new();
    for (name, seed, tcp, local, knife) in &results {
        let d = (tcp / local - 1.0).abs();
        report += &format!("{name} seed {seed}: TCP {tcp:.3} mm, in process {local:.3} mm");
        if let Some((period, distance)) = knife {
            knife_edges.push(format!("{name} seed {seed}"));
            report += &format!(
                " (knife edge after period {period}: {:.3} mm from the corner, {:.1} % apart)",
                distance * 1e3,
                d * 100.0
            );
        } else {
            if d > worst.0 {
                worst = (d, name, seed);
            }
            if d > TCP_BOUND {
                beyond.push(format!("{name} seed {seed}"));
            }
        }
        report += "; ";
    }
    eprintln!(
        "worst difference {:.2} % ({} seed {}), knife edges {knife_edges:?}: {report}",
        worst.0 * 100.0,
        worst.1,
        worst.2
    );
    assert!(
        beyond.is_empty(),
        "RMSE over TCP differs from track by more than 5 % in {beyond:?}: {report}"
    );
    // Knife edges are rare, or the comparison would say little.
    assert!(knife_edges.len() <= 3, "{knife_edges:?}");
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
