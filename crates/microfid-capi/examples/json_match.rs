//! Compares two JSON Lines files value by value (the C examples' output against the CLI's).
//!
//! `json_match [--ignore KEY]... [--subset] [--tol T] EXPECTED ACTUAL`: line `i` of both must be
//! equal JSON objects, apart from the ignored keys (at any depth); with `--subset` ACTUAL may
//! carry keys EXPECTED does not (EXPECTED's keys are compared). Numbers are equal when they
//! differ by at most `T` (default 0: exactly equal). Exit code 0 when all lines match.

use std::process::ExitCode;

use serde_json::Value;

struct Options {
    ignore: Vec<String>,
    subset: bool,
    tol: f64,
}

fn matches(path: &str, want: &Value, got: &Value, o: &Options, diffs: &mut Vec<String>) {
    match (want, got) {
        (Value::Object(w), Value::Object(g)) => {
            for (k, wv) in w {
                if o.ignore.contains(k) {
                    continue;
                }
                match g.get(k) {
                    Some(gv) => matches(&format!("{path}.{k}"), wv, gv, o, diffs),
                    None => diffs.push(format!("{path}.{k}: missing")),
                }
            }
            if !o.subset {
                for k in g.keys() {
                    if !o.ignore.contains(k) && !w.contains_key(k) {
                        diffs.push(format!("{path}.{k}: unexpected"));
                    }
                }
            }
        }
        (Value::Array(w), Value::Array(g)) if w.len() == g.len() => {
            for (i, (wv, gv)) in w.iter().zip(g).enumerate() {
                matches(&format!("{path}[{i}]"), wv, gv, o, diffs);
            }
        }
        (Value::Number(w), Value::Number(g)) => {
            let (w, g) = (
                w.as_f64().unwrap_or(f64::NAN),
                g.as_f64().unwrap_or(f64::NAN),
            );
            let close = (w - g).abs() <= o.tol; // false for NaN
            if !close {
                diffs.push(format!("{path}: {w} vs {g}"));
            }
        }
        _ if want == got => {}
        _ => diffs.push(format!("{path}: {want} vs {got}")),
    }
}

fn read(path: &str) -> Result<Vec<Value>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).map_err(|e| format!("{path}: {e}: {l}")))
        .collect()
}

fn main() -> ExitCode {
    let mut o = Options {
        ignore: Vec::new(),
        subset: false,
        tol: 0.0,
    };
    let mut files = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--ignore" => o.ignore.extend(args.next()),
            "--subset" => o.subset = true,
            "--tol" => o.tol = args.next().and_then(|t| t.parse().ok()).unwrap_or(f64::NAN),
            _ => files.push(a),
        }
    }
    if files.len() != 2 || o.tol.is_nan() {
        eprintln!("usage: json_match [--ignore KEY]... [--subset] [--tol T] EXPECTED ACTUAL");
        return ExitCode::from(2);
    }
    let (want, got) = match (read(&files[0]), read(&files[1])) {
        (Ok(w), Ok(g)) => (w, g),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("json_match: {e}");
            return ExitCode::from(2);
        }
    };
    let mut diffs = Vec::new();
    if want.len() != got.len() {
        diffs.push(format!("{} lines vs {}", want.len(), got.len()));
    }
    let mut values = 0usize;
    for (i, (w, g)) in want.iter().zip(&got).enumerate() {
        matches(&format!("line {}", i + 1), w, g, &o, &mut diffs);
        values += count(w);
    }
    if diffs.is_empty() {
        println!(
            "json_match: {} and {} agree: {} lines, {values} values (tolerance {})",
            files[0],
            files[1],
            want.len(),
            o.tol
        );
        ExitCode::SUCCESS
    } else {
        for d in diffs.iter().take(20) {
            eprintln!("json_match: {d}");
        }
        eprintln!("json_match: {} differences", diffs.len());
        ExitCode::from(1)
    }
}

/// Number of scalar values in `v` (to report what was compared).
fn count(v: &Value) -> usize {
    match v {
        Value::Object(m) => m.values().map(count).sum(),
        Value::Array(a) => a.iter().map(count).sum(),
        _ => 1,
    }
}
