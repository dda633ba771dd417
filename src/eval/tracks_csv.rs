//! The `frame,id,x,y,z` CSV that ground truth and tracker output share.
//!
//! One row per person per frame: frame index, track or person id (non-negative integers),
//! and the ground point in world metres. Rows may come in any order; an id may appear at
//! most once per frame.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use glam::DVec3;

use super::EvalError;

/// The column names, in the order cuetrack writes them.
pub const COLUMNS: [&str; 5] = ["frame", "id", "x", "y", "z"];

/// One tracked or true position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackPoint {
    pub id: u64,
    pub position_m: DVec3,
}

/// All rows of a tracks file, by frame; within a frame sorted by id.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrackTable {
    pub frames: BTreeMap<u64, Vec<TrackPoint>>,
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
        let rows = self.frames.entry(frame).or_default();
        match rows.binary_search_by_key(&point.id, |p| p.id) {
            Ok(_) => false,
            Err(at) => {
                rows.insert(at, point);
                true
            }
        }
    }

    pub fn read(path: &Path) -> Result<TrackTable, EvalError> {
        let file = std::fs::File::open(path).map_err(|source| EvalError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_reader(file, path)
    }

    /// Parses CSV text; `path` names the source in errors.
    pub fn from_reader(reader: impl std::io::Read, path: &Path) -> Result<TrackTable, EvalError> {
        let bad = |line: u64, message: String| EvalError::Format {
            path: PathBuf::from(path),
            line,
            message,
        };
        let mut csv = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(reader);
        let headers = csv.headers().map_err(|e| bad(1, e.to_string()))?.clone();
        let mut index = [0usize; 5];
        for (slot, name) in index.iter_mut().zip(COLUMNS) {
            *slot = headers
                .iter()
                .position(|h| h.eq_ignore_ascii_case(name))
                .ok_or_else(|| {
                    bad(
                        1,
                        format!("missing column \"{name}\" (header must name frame,id,x,y,z)"),
                    )
                })?;
        }
        let mut table = TrackTable::default();
        let mut first_line: BTreeMap<(u64, u64), u64> = BTreeMap::new();
        for record in csv.records() {
            let record = record.map_err(|e| {
                let line = e.position().map(|p| p.line()).unwrap_or(0);
                bad(line, e.to_string())
            })?;
            let line = record.position().map(|p| p.line()).unwrap_or(0);
            let field = |i: usize| record.get(index[i]).unwrap_or("");
            let integer = |i: usize| {
                field(i).parse::<u64>().map_err(|_| {
                    bad(
                        line,
                        format!(
                            "{} \"{}\" is not a non-negative integer",
                            COLUMNS[i],
                            field(i)
                        ),
                    )
                })
            };
            let real = |i: usize| {
                field(i)
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        bad(
                            line,
                            format!("{} \"{}\" is not a finite number", COLUMNS[i], field(i)),
                        )
                    })
            };
            let frame = integer(0)?;
            let id = integer(1)?;
            let position_m = DVec3::new(real(2)?, real(3)?, real(4)?);
            if !table.insert(frame, TrackPoint { id, position_m }) {
                let first = first_line.get(&(frame, id)).copied().unwrap_or(0);
                return Err(bad(
                    line,
                    format!("id {id} appears twice in frame {frame} (first on line {first})"),
                ));
            }
            first_line.insert((frame, id), line);
        }
        if table.is_empty() {
            return Err(bad(1, "no rows: the file is empty".into()));
        }
        Ok(table)
    }

    /// Writes the table with a header, frames ascending, ids ascending.
    pub fn write(&self, mut out: impl Write) -> std::io::Result<()> {
        writeln!(out, "{}", COLUMNS.join(","))?;
        for (frame, rows) in &self.frames {
            for p in rows {
                let v = p.position_m;
                writeln!(out, "{frame},{},{:.4},{:.4},{:.4}", p.id, v.x, v.y, v.z)?;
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
