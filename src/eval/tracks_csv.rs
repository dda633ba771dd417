//! The tables that ground truth and tracker output share, in two forms.
//!
//! - **cuetrack's CSV**: a header naming `frame,id,x,y,z` (any column order), then one row
//!   per person per frame: frame index counted from 0, track or person id (non-negative
//!   integers), and the ground point in world metres.
//! - **MOTChallenge 3D rows** (as in MOT15's 3D ground truth): no header, ten columns
//!   `frame,id,bb_left,bb_top,bb_width,bb_height,flag,x,y,z`, frames counted from 1 (so MOT
//!   frame n is cuetrack frame n - 1), x, y, z in world metres. The box columns are read
//!   as numbers but not used; cuetrack writes them as `-1,-1,-1,-1,1`. A row whose flag is
//!   0 is MOT's "ignore": it goes to [`TrackTable::ignored`], not to the frames (in ground
//!   truth, a person not to be scored; [`crate::eval::evaluate`] says how it is honoured).
//!
//! A file whose first line starts with a number is read as MOT rows. Rows may come in any
//! order; an id may appear at most once per frame.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use glam::DVec3;

use super::EvalError;

use crate::files::FileError;

/// The column names, in the order cuetrack writes them.
pub const COLUMNS: [&str; 5] = ["frame", "id", "x", "y", "z"];

/// Columns of a MOTChallenge 3D row.
const MOT_FIELDS: usize = 10;

/// How a tracks table is written.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Deserialize,
    serde::Serialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum TrackFormat {
    /// `frame,id,x,y,z` with a header, frames from 0.
    #[default]
    Csv,
    /// MOTChallenge 3D rows without a header, frames from 1.
    Mot,
}

impl TrackFormat {
    /// The header line, if the format has one.
    pub fn header(self) -> Option<String> {
        match self {
            TrackFormat::Csv => Some(COLUMNS.join(",")),
            TrackFormat::Mot => None,
        }
    }

    /// One row, without its line end.
    pub fn row(self, frame: u64, id: u64, p: DVec3) -> String {
        match self {
            TrackFormat::Csv => format!("{frame},{id},{:.4},{:.4},{:.4}", p.x, p.y, p.z),
            TrackFormat::Mot => format!(
                "{},{id},-1,-1,-1,-1,1,{:.4},{:.4},{:.4}",
                frame + 1,
                p.x,
                p.y,
                p.z
            ),
        }
    }
}

/// One tracked or true position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackPoint {
    pub id: u64,
    pub position_m: DVec3,
}

/// Adds a row to `rows` keeping each frame sorted by id; false (and no change) if the id
/// is already in that frame.
fn insert_row(rows: &mut BTreeMap<u64, Vec<TrackPoint>>, frame: u64, point: TrackPoint) -> bool {
    let rows = rows.entry(frame).or_default();
    match rows.binary_search_by_key(&point.id, |p| p.id) {
        Ok(_) => false,
        Err(at) => {
            rows.insert(at, point);
            true
        }
    }
}

/// All rows of a tracks file, by frame; within a frame sorted by id.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrackTable {
    pub frames: BTreeMap<u64, Vec<TrackPoint>>,
    /// MOT rows flagged 0 (ignore), by frame, sorted by id.
    pub ignored: BTreeMap<u64, Vec<TrackPoint>>,
}

/// A format error at `line` of `path`.
fn format_error(path: &Path, line: u64, message: String) -> EvalError {
    EvalError::File(FileError::at_line(PathBuf::from(path), line, message))
}

/// Whether `text` is MOTChallenge rows without a header: its first character (after
/// whitespace and a byte-order mark) starts a number.
fn looks_like_mot(text: &[u8]) -> bool {
    let first = text
        .iter()
        .copied()
        .find(|b| !b.is_ascii_whitespace() && *b != 0xEF && *b != 0xBB && *b != 0xBF);
    first.is_some_and(|b| b.is_ascii_digit() || b == b'-' || b == b'+')
}

/// Where frame, id, x, y, z are among the header's columns (any case, any order).
fn header_columns(headers: &csv::StringRecord) -> Result<[usize; 5], String> {
    let mut index = [0usize; 5];
    for (slot, name) in index.iter_mut().zip(COLUMNS) {
        *slot = headers
            .iter()
            .position(|h| h.eq_ignore_ascii_case(name))
            .ok_or_else(|| {
                format!(
                    "missing column \"{name}\" (the header must name frame,id,x,y,z, \
                     or the file must be MOTChallenge 3D rows without a header)"
                )
            })?;
    }
    Ok(index)
}

/// One row: its frame (zero-based), its point, and whether it is ignored (MOTChallenge
/// flag 0). `index` says where frame, id, x, y, z are.
fn parse_row(
    record: &csv::StringRecord,
    mot: bool,
    index: &[usize; 5],
) -> Result<(u64, TrackPoint, bool), String> {
    if mot && record.len() != MOT_FIELDS {
        return Err(format!(
            "{} fields; a MOTChallenge 3D row has {MOT_FIELDS}: \
             frame,id,bb_left,bb_top,bb_width,bb_height,flag,x,y,z",
            record.len()
        ));
    }
    let field = |i: usize| record.get(index[i]).unwrap_or("");
    let integer = |i: usize| {
        field(i).parse::<u64>().map_err(|_| {
            format!(
                "{} \"{}\" is not a non-negative integer",
                COLUMNS[i],
                field(i)
            )
        })
    };
    let real = |i: usize| {
        field(i)
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{} \"{}\" is not a finite number", COLUMNS[i], field(i)))
    };
    let frame = if mot {
        integer(0)?
            .checked_sub(1)
            .ok_or_else(|| "frame 0: MOTChallenge frames count from 1".to_owned())?
    } else {
        integer(0)?
    };
    let id = integer(1)?;
    let position_m = DVec3::new(real(2)?, real(3)?, real(4)?);
    let ignore = mot && {
        let flag = record.get(6).unwrap_or("");
        match flag.parse::<f64>().ok().filter(|v| v.is_finite()) {
            Some(v) => v == 0.0,
            None => return Err(format!("flag \"{flag}\" is not a number")),
        }
    };
    Ok((frame, TrackPoint { id, position_m }, ignore))
}

impl TrackTable {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.frames.values().map(Vec::len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Adds a row; returns false (and changes nothing) if the id is already in that frame.
    pub fn insert(&mut self, frame: u64, point: TrackPoint) -> bool {
        insert_row(&mut self.frames, frame, point)
    }

    pub fn read(path: &Path) -> Result<TrackTable, EvalError> {
        let bytes = std::fs::read(path).map_err(FileError::read(path))?;
        Self::from_reader(bytes.as_slice(), path)
    }

    /// Parses either form (see the module docs); `path` names the source in errors.
    pub fn from_reader(
        mut reader: impl std::io::Read,
        path: &Path,
    ) -> Result<TrackTable, EvalError> {
        let bad = |line: u64, message: String| format_error(path, line, message);
        let mut text = Vec::new();
        reader
            .read_to_end(&mut text)
            .map_err(FileError::read(path))?;
        let mot = looks_like_mot(&text);
        let mut csv = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .has_headers(!mot)
            .flexible(mot)
            .from_reader(text.as_slice());
        // Where frame, id, x, y, z are in a row.
        let index = if mot {
            [0usize, 1, 7, 8, 9]
        } else {
            let headers = csv.headers().map_err(|e| bad(1, e.to_string()))?.clone();
            header_columns(&headers).map_err(|m| bad(1, m))?
        };
        let mut table = TrackTable::default();
        let mut first_line: BTreeMap<(u64, u64), u64> = BTreeMap::new();
        for record in csv.records() {
            let record = record.map_err(|e| {
                let line = e.position().map(|p| p.line()).unwrap_or(0);
                bad(line, e.to_string())
            })?;
            let line = record.position().map(|p| p.line()).unwrap_or(0);
            let (frame, point, ignore) =
                parse_row(&record, mot, &index).map_err(|m| bad(line, m))?;
            let id = point.id;
            // `first_line` holds every (frame, id) read so far, scored or ignored.
            if let Some(&first) = first_line.get(&(frame, id)) {
                return Err(bad(
                    line,
                    format!("id {id} appears twice in frame {frame} (first on line {first})"),
                ));
            }
            let rows = if ignore {
                &mut table.ignored
            } else {
                &mut table.frames
            };
            insert_row(rows, frame, point);
            first_line.insert((frame, id), line);
        }
        if table.is_empty() && table.ignored.is_empty() {
            return Err(bad(1, "no rows: the file is empty".into()));
        }
        Ok(table)
    }

    /// Writes the table as cuetrack's CSV, frames ascending, ids ascending.
    pub fn write(&self, out: impl Write) -> std::io::Result<()> {
        self.write_as(TrackFormat::Csv, out)
    }

    /// Writes the table in `format`, frames ascending, ids ascending.
    pub fn write_as(&self, format: TrackFormat, mut out: impl Write) -> std::io::Result<()> {
        if let Some(header) = format.header() {
            writeln!(out, "{header}")?;
        }
        for (frame, rows) in &self.frames {
            for p in rows {
                writeln!(out, "{}", format.row(*frame, p.id, p.position_m))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<TrackTable, EvalError> {
        TrackTable::from_reader(text.as_bytes(), Path::new("t.csv"))
    }

    #[test]
    fn rows_in_any_order_and_any_column_order() {
        let t = parse("id,frame,x,y,z\n2,5,1,2,0\n1,5,0,0,0\n1,3,0.5,0.5,0\n").unwrap();
        assert_eq!(t.len(), 3);
        assert_eq!(t.frames[&5][0].id, 1);
        let mut out = Vec::new();
        t.write(&mut out).unwrap();
        assert_eq!(parse(std::str::from_utf8(&out).unwrap()).unwrap(), t);
    }

    #[test]
    fn mot_rows_read_one_based_and_round_trip() {
        // Two rows of MOT15's 3D ground truth for PETS09-S2L1, with CRLF line ends.
        let text =
            "1,1,517,122,26,66,1,-2.4473,-1.7924,0\r\n1,2,432,94,24,62,1,-4.8157,-2.6913,0\r\n";
        let t = parse(text).unwrap();
        assert_eq!(t.frames.keys().copied().collect::<Vec<_>>(), vec![0]);
        assert_eq!(
            t.frames[&0][1].position_m,
            DVec3::new(-4.8157, -2.6913, 0.0)
        );
        let mut out = Vec::new();
        t.write_as(TrackFormat::Mot, &mut out).unwrap();
        let written = std::str::from_utf8(&out).unwrap();
        assert!(written.starts_with("1,1,-1,-1,-1,-1,1,-2.4473,-1.7924,0.0000\n"));
        assert_eq!(parse(written).unwrap(), t);
        for (bad, word) in [
            ("0,1,0,0,0,0,1,0,0,0\n", "count from 1"),
            ("1,1,0,0,0,0,1,0,0\n", "9 fields"),
            ("1,1,0,0,0,0,1,0,x,0\n", "\"x\""),
        ] {
            let err = parse(bad).unwrap_err().to_string();
            assert!(
                err.contains("line 1") && err.contains(word),
                "{bad:?}: {err}"
            );
        }
    }

    #[test]
    fn bad_input_names_file_and_line() {
        let cases = [
            ("frame,id,x,y\n1,1,0,0\n", "line 1", "\"z\""),
            ("frame,id,x,y,z\n1,1,0,0,0\n2,1,abc,0,0\n", "line 3", "abc"),
            ("frame,id,x,y,z\n1,1,0,0,0\n1,1,0,1,0\n", "line 3", "twice"),
            ("frame,id,x,y,z\n", "line 1", "empty"),
            ("", "line 1", "missing column"),
            ("frame,id,x,y,z\n1,-4,0,0,0\n", "line 2", "non-negative"),
            ("frame,id,x,y,z\n1,2,0,0\n", "line 2", "field"),
            ("frame,id,x,y,z\n1,2,0,NaN,0\n", "line 2", "finite"),
        ];
        for (text, line, word) in cases {
            let err = parse(text).unwrap_err().to_string();
            assert!(
                err.contains("t.csv") && err.contains(line) && err.contains(word),
                "{text:?}: {err}"
            );
        }
    }
}
