//! The command-line contract, read from the `--help` of every subcommand (listed from
//! `truss --help`, so a new subcommand is covered without editing this file):
//! the shared flags have one value name and one help text everywhere, every subcommand
//! selects its truss and prints JSON the same way, every subcommand that solves control steps
//! takes the problem options, and every numeric option accepts a leading minus.

use std::collections::BTreeMap;
use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Flags that must mean the same wherever they appear.
const SHARED: [&str; 8] = [
    "--broken",
    "--prediction",
    "--sigma-min",
    "--solver",
    "--json",
    "--out",
    "--preset",
    "--truss",
];

/// An option line of a `--help` page.
#[derive(Debug, Clone)]
struct Opt {
    /// `--name`.
    long: String,
    /// `<VALUE>` without the brackets; empty for a flag.
    value: String,
    /// Help text without its `[default: …]` and `[possible values: …]` parts.
    help: String,
    /// The `[default: …]` text, if shown.
    default: Option<String>,
    /// The `[possible values: …]` text, if shown.
    possible: Option<String>,
}

fn truss(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_truss"))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run truss {}: {e}", args.join(" ")))
}

fn stdout(args: &[&str]) -> String {
    let out = truss(args);
    assert!(out.status.success(), "truss {} failed", args.join(" "));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The subcommands listed under `Commands:` in `truss --help`, without `help`.
fn subcommands() -> Vec<String> {
    let text = stdout(&["--help"]);
    let names: Vec<String> = text
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| *n != "help")
        .map(str::to_string)
        .collect();
    assert!(names.len() >= 2, "no subcommands found in:\n{text}");
    names
}

/// Cut a trailing `[tag: …]` out of `help`.
fn take_bracket(help: &mut String, tag: &str) -> Option<String> {
    let start = help.rfind(&format!("[{tag}: "))?;
    let end = start + help[start..].find(']')?;
    let inner = help[start + tag.len() + 3..end].to_string();
    help.replace_range(start..=end, "");
    *help = help.trim().to_string();
    Some(inner)
}

/// The option entries of a `--help` page as (spec, help): clap prints the help after the
/// spec on the same line, or on the following lines when the specs are long.
fn entries(text: &str) -> Vec<(String, String)> {
    let mut entries: Vec<(String, String)> = Vec::new();
    for line in text
        .lines()
        .skip_while(|l| !l.starts_with("Options:"))
        .skip(1)
    {
        let t = line.trim();
        if t.starts_with('-') {
            let (spec, help) = t.split_once("  ").unwrap_or((t, ""));
            entries.push((spec.to_string(), help.trim().to_string()));
        } else if let Some((_, help)) = entries.last_mut().filter(|_| !t.is_empty()) {
            help.push_str(if help.is_empty() { "" } else { " " });
            help.push_str(t);
        }
    }
    entries
}

/// The long options of `truss SUB --help`.
fn options(sub: &str) -> Vec<Opt> {
    let text = stdout(&[sub, "--help"]);
    let mut opts = Vec::new();
    for (spec, help) in entries(&text) {
        let spec = match spec.split_once(", --") {
            Some((short, rest)) if short.len() == 2 => rest,
            _ => match spec.strip_prefix("--") {
                Some(rest) => rest,
                None => continue,
            },
        };
        let (name, value) = spec.split_once(' ').unwrap_or((spec, ""));
        let mut help = help;
        let possible = take_bracket(&mut help, "possible values");
        let default = take_bracket(&mut help, "default");
        opts.push(Opt {
            long: format!("--{name}"),
            value: value
                .trim_start_matches('<')
                .trim_end_matches('>')
                .to_string(),
            help,
            default,
            possible,
        });
    }
    assert!(!opts.is_empty(), "no options found in `truss {sub} --help`");
    opts
}

fn all_options() -> BTreeMap<String, Vec<Opt>> {
    subcommands()
        .into_iter()
        .map(|s| {
            let o = options(&s);
            (s, o)
        })
        .collect()
}

fn has(opts: &[Opt], long: &str) -> bool {
    opts.iter().any(|o| o.long == long)
}

/// Each shared flag has one value name and one set of possible values everywhere, and one
/// help text: every occurrence starts with the shortest one (a subcommand may only add what
/// the flag means there after it).
#[test]
fn shared_flags_agree_across_subcommands() {
    let all = all_options();
    let mut problems = Vec::new();
    for flag in SHARED {
        let uses: Vec<(&String, &Opt)> = all
            .iter()
            .filter_map(|(s, opts)| opts.iter().find(|o| o.long == flag).map(|o| (s, o)))
            .collect();
        let Some(shortest) = uses.iter().map(|(_, o)| &o.help).min_by_key(|h| h.len()) else {
            continue;
        };
        let (first_sub, first) = uses[0];
        for (sub, o) in &uses {
            if o.value != first.value {
                problems.push(format!(
                    "{flag}: value name <{}> in {sub}, <{}> in {first_sub}",
                    o.value, first.value
                ));
            }
            if o.possible != first.possible {
                problems.push(format!(
                    "{flag}: possible values {:?} in {sub}, {:?} in {first_sub}",
                    o.possible, first.possible
                ));
            }
            if !o.help.starts_with(shortest.as_str()) {
                problems.push(format!(
                    "{flag}: help in {sub} is {:?}, expected it to start with {shortest:?}",
                    o.help
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// The backend names in `--solver`'s help are those of the registry.
#[test]
fn solver_help_lists_the_registry() {
    let expected = format!("Backend: {}", solvers::available().join(", "));
    for (sub, opts) in all_options() {
        if let Some(o) = opts.iter().find(|o| o.long == "--solver") {
            assert!(
                o.help.starts_with(&expected),
                "truss {sub} --solver: {:?} does not start with {expected:?}",
                o.help
            );
        }
    }
}

/// Every subcommand selects its truss with --preset/--truss and prints JSON with --json;
/// every one that solves control steps (has --solver) takes --prediction, --sigma-min and
/// --broken.
#[test]
fn every_subcommand_has_the_common_and_problem_flags() {
    let mut problems = Vec::new();
    for (sub, opts) in all_options() {
        for flag in ["--json", "--preset", "--truss"] {
            if !has(&opts, flag) {
                problems.push(format!("truss {sub} has no {flag}"));
            }
        }
        if has(&opts, "--solver") {
            for flag in ["--prediction", "--sigma-min", "--broken"] {
                if !has(&opts, flag) {
                    problems.push(format!("truss {sub} has --solver but no {flag}"));
                }
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// The required options of `truss SUB`, from its usage line, each with a harmless value.
fn required_args(sub: &str) -> Vec<String> {
    let text = stdout(&[sub, "--help"]);
    let usage = text
        .lines()
        .find(|l| l.starts_with("Usage:"))
        .unwrap_or_else(|| panic!("no usage line in `truss {sub} --help`"));
    let mut args = Vec::new();
    let mut words = usage.split_whitespace().peekable();
    while let Some(w) = words.next() {
        if w.starts_with("--") {
            args.push(w.to_string());
            if let Some(v) = words.next_if(|v| v.starts_with('<')) {
                args.push(if v.contains(',') { "0.01,0.01" } else { "1" }.to_string());
            }
        }
    }
    args
}

/// How long a command with a negative value may run before it counts as accepted (it parsed
/// and is computing).
const PATIENCE: Duration = Duration::from_secs(5);

/// Run `truss ARGS`; `None` when it ran past [`PATIENCE`] (then it was killed), else its
/// exit success and standard error.
fn run_briefly(args: &[String]) -> Option<(bool, String)> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_truss"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run truss: {e}"));
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap_or_else(|e| panic!("wait: {e}")) {
            let mut err = String::new();
            if let Some(mut s) = child.stderr.take() {
                let _ = s.read_to_string(&mut err);
            }
            return Some((status.success(), err));
        }
        if start.elapsed() > PATIENCE {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Every option whose help shows a numeric default, and every list-valued option, accepts a
/// leading minus: the value reaches the option's own validation, whose error (if any) is one
/// `error: …` line, never clap's "unexpected argument".
#[test]
fn numeric_options_accept_a_leading_minus() {
    let mut problems = Vec::new();
    let mut tried = 0;
    for (sub, opts) in all_options() {
        let required = required_args(&sub);
        for o in &opts {
            let numeric = o
                .default
                .as_deref()
                .is_some_and(|d| d.parse::<f64>().is_ok());
            let list = o.value.contains(',');
            if !(numeric || list) || o.possible.is_some() {
                continue;
            }
            let value = if list { "-0.01,0.01" } else { "-1" };
            let mut args: Vec<String> = vec![sub.clone()];
            let mut rest = required.clone();
            if let Some(k) = rest.iter().position(|a| *a == o.long) {
                rest.drain(k..k + 2);
            }
            args.extend(rest);
            args.extend([o.long.clone(), value.to_string()]);
            tried += 1;
            let Some((ok, err)) = run_briefly(&args) else {
                continue;
            };
            let err = err.trim();
            let shown = format!("truss {}", args.join(" "));
            if err.contains("unexpected argument") {
                problems.push(format!("{shown}: {err}"));
            } else if !ok && (err.lines().count() != 1 || !err.starts_with("error: ")) {
                problems.push(format!("{shown}: not one `error:` line: {err:?}"));
            }
        }
    }
    assert!(tried > 10, "only {tried} numeric options found");
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
