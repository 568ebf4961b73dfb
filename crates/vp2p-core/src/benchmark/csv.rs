//! The per-pair CSV of a benchmark run: one header line, then one line per [`PairRecord`].
//!
//! Fields holding a comma, a quote or a line break are quoted (RFC 4180, quotes doubled);
//! floats are written in Rust's shortest round-trip form, so reading a row back gives the very
//! same record (and a resumed run the very same summary). Missing values are empty fields.

use crate::error::{Error, Result};
use crate::metrics::PoseError;

use super::record::{PairRecord, Status};
use super::StageTimes;

/// The column names, in order.
pub const COLUMNS: [&str; 19] = [
    "model",
    "sequence",
    "frame",
    "camera",
    "status",
    "rte_m",
    "rre_deg",
    "rre_geodesic_deg",
    "inliers",
    "correspondences",
    "load_ms",
    "preprocess_ms",
    "plan_ms",
    "network_ms",
    "match_ms",
    "pnp_ms",
    "refine_ms",
    "total_ms",
    "error",
];

/// The header line, with its line break.
pub fn header() -> String {
    format!("{}\n", COLUMNS.join(","))
}

fn quote(field: &str) -> String {
    if field.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", field.replace('"', "\"\""))
    } else {
        field.to_string()
    }
}

/// One record as a CSV line, with its line break. The message goes on one line.
pub fn to_line(r: &PairRecord) -> String {
    let e = r.pose_error;
    let opt = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
    let mut fields = vec![
        quote(&r.model),
        quote(&r.sequence),
        quote(&r.frame),
        quote(&r.camera),
        r.status.as_str().to_string(),
        opt(e.map(|e| e.rte_m)),
        opt(e.map(|e| e.rre_deg)),
        opt(e.map(|e| e.rre_geodesic_deg)),
        r.inliers.to_string(),
        r.correspondences.to_string(),
    ];
    fields.extend(r.times.to_array().iter().map(|t| t.to_string()));
    fields.push(quote(&r.message.replace(['\n', '\r'], " ")));
    format!("{}\n", fields.join(","))
}

/// Splits one CSV line (without its line break) into fields.
pub fn split_line(line: &str) -> std::result::Result<Vec<String>, String> {
    let mut fields = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    let mut at_start = true;
    while let Some(c) = chars.next() {
        if quoted {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    chars.next();
                    cur.push('"');
                } else {
                    quoted = false;
                    if !matches!(chars.peek(), None | Some(',')) {
                        return Err("text after a closing quote".into());
                    }
                }
            } else {
                cur.push(c);
            }
        } else if c == ',' {
            fields.push(std::mem::take(&mut cur));
            at_start = true;
            continue;
        } else if c == '"' && at_start {
            quoted = true;
        } else {
            cur.push(c);
        }
        at_start = false;
    }
    if quoted {
        return Err("unterminated quote".into());
    }
    fields.push(cur);
    Ok(fields)
}

/// Parses one data line (without its line break); `what` of the error says what is wrong.
pub fn from_line(line: &str) -> std::result::Result<PairRecord, String> {
    let f = split_line(line)?;
    if f.len() != COLUMNS.len() {
        return Err(format!("{} fields, expected {}", f.len(), COLUMNS.len()));
    }
    // Errors and times are distances, angles and durations: finite and never negative (a NaN,
    // an infinity or a negative value would corrupt the summary's means).
    let num = |i: usize| match f[i].parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        Ok(_) => Err(format!("{} '{}' is not a finite, non-negative number", COLUMNS[i], f[i])),
        Err(_) => Err(format!("{} '{}' is not a number", COLUMNS[i], f[i])),
    };
    let count = |i: usize| {
        f[i].parse::<usize>().map_err(|_| format!("{} '{}' is not a count", COLUMNS[i], f[i]))
    };
    let status = Status::parse(&f[4])
        .ok_or_else(|| format!("status '{}' is not posed, no_pose or error", f[4]))?;
    let pose_error = if f[5].is_empty() && f[6].is_empty() && f[7].is_empty() {
        None
    } else {
        Some(PoseError { rte_m: num(5)?, rre_deg: num(6)?, rre_geodesic_deg: num(7)? })
    };
    if (status == Status::Posed) != pose_error.is_some() {
        return Err(format!(
            "status '{}' with{} errors",
            f[4],
            if pose_error.is_some() { "" } else { "out" }
        ));
    }
    let mut times = [0.0; 8];
    for (k, t) in times.iter_mut().enumerate() {
        *t = num(10 + k)?;
    }
    let (inliers, correspondences) = (count(8)?, count(9)?);
    if inliers > correspondences {
        return Err(format!("{inliers} inliers of only {correspondences} correspondences"));
    }
    Ok(PairRecord {
        model: f[0].clone(),
        sequence: f[1].clone(),
        frame: f[2].clone(),
        camera: f[3].clone(),
        status,
        pose_error,
        inliers,
        correspondences,
        times: StageTimes::from_array(times),
        message: f[18].clone(),
    })
}

/// Checks a header line (without its line break).
pub fn check_header(path: &std::path::Path, line: &str) -> Result<()> {
    if line.trim_end_matches('\r') == COLUMNS.join(",") {
        Ok(())
    } else {
        Err(Error::Header {
            path: path.to_path_buf(),
            line: 1,
            what: format!("not a vp2p bench CSV: expected the columns {}", COLUMNS.join(",")),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(status: Status) -> PairRecord {
        PairRecord {
            model: "m,1 \"quoted\"".into(),
            sequence: "09".into(),
            frame: "000042".into(),
            camera: "2".into(),
            status,
            pose_error: (status == Status::Posed).then_some(PoseError {
                rte_m: 0.1 + 0.2,
                rre_deg: 1.0 / 3.0,
                rre_geodesic_deg: 1e-300,
            }),
            inliers: 17,
            correspondences: 2800,
            times: StageTimes::from_array([
                1.5,
                2.25,
                3.0,
                4.0,
                5.0,
                6.0,
                0.0,
                std::f64::consts::PI,
            ]),
            message: if status == Status::Error {
                "a.bin: size 3, \"bad\"\nsecond line".into()
            } else {
                String::new()
            },
        }
    }

    #[test]
    fn rows_round_trip_exactly() {
        for status in [Status::Posed, Status::NoPose, Status::Error] {
            let r = record(status);
            let line = to_line(&r);
            assert_eq!(line.matches('\n').count(), 1, "{line}");
            let back = from_line(line.trim_end_matches('\n')).unwrap();
            let mut want = r.clone();
            want.message = want.message.replace('\n', " ");
            assert_eq!(back, want);
        }
        assert_eq!(split_line("a,\"b,c\",,\"d\"\"e\"").unwrap(), ["a", "b,c", "", "d\"e"]);
    }

    #[test]
    fn malformed_rows_are_errors() {
        let good = to_line(&record(Status::Posed));
        let good = good.trim_end();
        assert!(from_line(&good[..good.len() / 2]).is_err());
        assert!(from_line(&good.replace("posed", "maybe")).unwrap_err().contains("status 'maybe'"));
        assert!(from_line("\"unterminated,1").is_err());
        let no_err = to_line(&record(Status::NoPose)).replace("no_pose", "posed");
        assert!(from_line(no_err.trim_end()).unwrap_err().contains("without errors"));
        assert!(check_header(std::path::Path::new("x.csv"), "a,b").is_err());
        assert!(check_header(std::path::Path::new("x.csv"), header().trim_end()).is_ok());
    }
}
