//! `vp2p calibrate --pairs LIST.csv`: a drive given as a list of image and scan files, for a
//! recording that follows no dataset layout.
//!
//! The list is UTF-8 CSV (RFC 4180 quoting, as `vp2p bench` writes its records; a leading byte
//! order mark and `\r\n` line ends are taken): a header naming at least the columns `image` and
//! `cloud` (and optionally `name`; other columns are ignored), then one row per frame. Paths are
//! relative to the list's folder, or absolute. A frame's name is its `name`, else its scan's
//! file stem (with `-rowN` added where two rows' stems are the same). The list is at most
//! [`MAX_LIST_BYTES`] bytes and [`MAX_ROWS`] rows.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use vp2p_core::names::{shown_text, Shown};

/// The largest list read (16 MiB: some 100,000 rows of long paths).
pub const MAX_LIST_BYTES: u64 = 16 << 20;

/// The most rows a list may hold (each frame is held in memory while the drive is calibrated).
pub const MAX_ROWS: usize = 100_000;

/// One row of the list.
#[derive(Clone, Debug, PartialEq)]
pub struct PairRow {
    /// Position among the data rows, from 1 (what errors name).
    pub row: usize,
    /// Line of the file, from 1.
    pub line: usize,
    pub name: String,
    pub image: PathBuf,
    pub cloud: PathBuf,
}

/// A pair list, read and checked for form (its files are not opened).
#[derive(Clone, Debug)]
pub struct PairList {
    pub rows: Vec<PairRow>,
}

impl PairList {
    /// Reads `path`: UTF-8, at most [`MAX_LIST_BYTES`], a header with `image` and `cloud`, at
    /// least one row, every row with as many fields as the header and both paths given.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = vp2p_core::io::file::read_file(path, MAX_LIST_BYTES, "a pair list")?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let at = e.utf8_error().valid_up_to();
            let line = e.as_bytes()[..at].iter().filter(|&&b| b == b'\n').count() + 1;
            anyhow::anyhow!(
                "{}: line {line}: not UTF-8 text (at byte {at}); save the list as UTF-8",
                path.shown()
            )
        })?;
        let rows = parse(path, &text)?;
        Ok(Self { rows })
    }
}

/// A frame name that is safe as part of a file name (`overlay_NAME.png`): not empty, no path
/// separator or control character, not `.` or `..`.
fn check_name(name: &str) -> std::result::Result<(), String> {
    if name.is_empty() {
        return Err("the name is empty".into());
    }
    if name == "."
        || name == ".."
        || name.contains(['/', '\\'])
        || name.chars().any(char::is_control)
    {
        return Err(format!("the name '{}' is not usable in a file name", shown_text(name)));
    }
    Ok(())
}

/// The rows of the list `text` read from `path`.
pub fn parse(path: &Path, text: &str) -> Result<Vec<PairRow>> {
    let p = path.shown();
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut lines = text
        .split('\n')
        .map(|l| l.strip_suffix('\r').unwrap_or(l))
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((header_line, header)) = lines.next() else {
        bail!("{p}: the pair list is empty (expected a header with the columns image and cloud)");
    };
    let columns: Vec<String> = vp2p_core::benchmark::csv::split_line(header)
        .map_err(|e| anyhow::anyhow!("{p}: line {header_line}: the header: {e}"))?
        .into_iter()
        .map(|c| c.trim().to_ascii_lowercase())
        .collect();
    let column = |name: &str| -> Result<Option<usize>> {
        let at: Vec<usize> = (0..columns.len()).filter(|&i| columns[i] == name).collect();
        match at.as_slice() {
            [] => Ok(None),
            [i] => Ok(Some(*i)),
            _ => bail!("{p}: line {header_line}: the header names the column {name} twice"),
        }
    };
    let need = |name: &str| -> Result<usize> {
        column(name)?.ok_or_else(|| {
            anyhow::anyhow!(
                "{p}: line {header_line}: the header has no column {name} (columns: {}; expected image and cloud, optionally name)",
                shown_text(&columns.join(", "))
            )
        })
    };
    let (image_at, cloud_at, name_at) = (need("image")?, need("cloud")?, column("name")?);
    let mut rows = Vec::new();
    for (line, text) in lines {
        let row = rows.len() + 1;
        if row > MAX_ROWS {
            bail!("{p}: more than {MAX_ROWS} rows; split the drive or choose rows with --every");
        }
        let at = format!("{p}: row {row} (line {line})");
        let fields = vp2p_core::benchmark::csv::split_line(text)
            .map_err(|e| anyhow::anyhow!("{at}: {e}"))?;
        if fields.len() != columns.len() {
            bail!("{at}: {} fields, the header has {}", fields.len(), columns.len());
        }
        let file = |i: usize, what: &str| -> Result<PathBuf> {
            let f = fields[i].trim();
            if f.is_empty() {
                bail!("{at}: no {what} path");
            }
            let f = Path::new(f);
            Ok(if f.is_absolute() { f.to_path_buf() } else { dir.join(f) })
        };
        let (image, cloud) = (file(image_at, "image")?, file(cloud_at, "cloud")?);
        let name = match name_at {
            Some(i) => {
                let n = fields[i].trim().to_string();
                check_name(&n).map_err(|e| anyhow::anyhow!("{at}: {e}"))?;
                n
            }
            None => String::new(),
        };
        rows.push(PairRow { row, line, name, image, cloud });
    }
    if rows.is_empty() {
        bail!("{p}: the pair list has a header but no rows");
    }
    name_rows(&p.to_string(), &mut rows, name_at.is_some())?;
    Ok(rows)
}

/// Names the rows without a `name` column after their scans' file stems (`-rowN` added to the
/// stems that repeat); given names must differ from one another.
fn name_rows(p: &str, rows: &mut [PairRow], given: bool) -> Result<()> {
    if given {
        let mut seen: HashMap<&str, usize> = HashMap::new();
        for r in rows.iter() {
            if let Some(first) = seen.insert(&r.name, r.row) {
                bail!(
                    "{p}: row {} (line {}): the name '{}' is also row {first}'s",
                    r.row,
                    r.line,
                    shown_text(&r.name)
                );
            }
        }
        return Ok(());
    }
    let stem = |r: &PairRow| {
        let s = r.cloud.file_name().and_then(|s| s.to_str()).unwrap_or("frame");
        // `000042.pcd.bin` is frame 000042.
        let s = s.split('.').next().filter(|s| !s.is_empty()).unwrap_or(s);
        if check_name(s).is_ok() {
            s.to_string()
        } else {
            "frame".to_string()
        }
    };
    let mut count: HashMap<String, usize> = HashMap::new();
    for r in rows.iter() {
        *count.entry(stem(r)).or_default() += 1;
    }
    for r in rows.iter_mut() {
        let s = stem(r);
        r.name = if count[&s] > 1 { format!("{s}-row{}", r.row) } else { s };
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(text: &str) -> Result<Vec<PairRow>> {
        parse(Path::new("/d/list.csv"), text)
    }

    #[test]
    fn paths_are_relative_to_the_list_and_names_default_to_the_stems() {
        let r = rows(
            "\u{feff}Image, cloud,extra\r\na.png,s/000001.bin,x\r\n\r\n/abs/b.png,\"q,r.pcd\",y\n",
        )
        .unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].image, Path::new("/d/a.png"));
        assert_eq!(r[0].cloud, Path::new("/d/s/000001.bin"));
        assert_eq!(r[0].name, "000001");
        assert_eq!((r[1].row, r[1].line), (2, 4));
        assert_eq!(r[1].image, Path::new("/abs/b.png"));
        assert_eq!(r[1].name, "q,r");
    }

    #[test]
    fn repeated_stems_get_the_row_and_given_names_must_differ() {
        let r = rows("image,cloud\na/1.png,a/0.bin\nb/1.png,b/0.bin\nc.png,c.bin\n").unwrap();
        let names: Vec<&str> = r.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["0-row1", "0-row2", "c"]);
        let e = rows("name,image,cloud\nx,a.png,a.bin\nx,b.png,b.bin\n").unwrap_err();
        assert!(e.to_string().contains("row 2 (line 3): the name 'x' is also row 1's"), "{e}");
        let e = rows("name,image,cloud\n../x,a.png,a.bin\n").unwrap_err();
        assert!(e.to_string().contains("not usable in a file name"), "{e}");
    }

    #[test]
    fn bad_lists_say_what_and_where() {
        let msg = |t: &str| rows(t).unwrap_err().to_string();
        assert!(msg("").contains("the pair list is empty"));
        assert!(msg("image,cloud\n").contains("a header but no rows"));
        assert!(msg("image,scan\na,b\n").contains("no column cloud"));
        assert!(msg("image,cloud,image\na,b,c\n").contains("column image twice"));
        assert!(msg("image,cloud\na.png,b.bin\nc.png\n").contains("row 2 (line 3): 1 fields"));
        assert!(msg("image,cloud\na.png, \n").contains("row 1 (line 2): no cloud path"));
        assert!(msg("image,cloud\n\"a.png,b.bin\n").contains("unterminated quote"));
    }
}
