//! The solid objects of a scene with ground truth, as they stand over time: what hides
//! people from the cameras besides other people (`objects.csv` of a synth output).
//!
//! A header naming `frame,object,min_x,min_y,min_z,max_x,max_y,max_z`, then for every
//! state of the scene (from its first frame, counted from 0, until the next state's) one
//! row per object: its index and its axis-aligned box in world metres. A state with no
//! objects is one row with an empty `object` and empty corners.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use glam::DVec3;

use super::EvalError;
use crate::files::FileError;
use crate::geometry::Solid;

/// The file a synth output lists its solid objects in.
pub const OBJECTS_FILE: &str = "objects.csv";

/// The column names, in order.
pub const OBJECT_COLUMNS: [&str; 8] = [
    "frame", "object", "min_x", "min_y", "min_z", "max_x", "max_y", "max_z",
];

/// The objects of every state, by the state's first frame: each object's number and box.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObjectTable {
    states: BTreeMap<u64, Vec<(u64, Solid)>>,
    /// The boxes alone, as [`ObjectTable::at`] gives them.
    solids: BTreeMap<u64, Vec<Solid>>,
}

impl ObjectTable {
    /// The objects standing at `frame`: those of the latest state that began by then.
    pub fn at(&self, frame: u64) -> &[Solid] {
        self.solids
            .range(..=frame)
            .next_back()
            .map_or(&[][..], |(_, s)| s.as_slice())
    }

    pub fn read(path: &Path) -> Result<ObjectTable, EvalError> {
        let bytes = std::fs::read(path).map_err(FileError::read(path))?;
        Self::from_reader(bytes.as_slice(), path)
    }

    /// Parses the table; `path` names the source in errors.
    pub fn from_reader(reader: impl std::io::Read, path: &Path) -> Result<ObjectTable, EvalError> {
        let bad = |line: u64, message: String| {
            EvalError::File(FileError::at_line(PathBuf::from(path), line, message))
        };
        let mut csv = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(reader);
        let headers = csv.headers().map_err(|e| bad(1, e.to_string()))?.clone();
        let names: Vec<&str> = headers.iter().collect();
        if names != OBJECT_COLUMNS {
            return Err(bad(
                1,
                format!(
                    "the header must be {}, not {}",
                    OBJECT_COLUMNS.join(","),
                    names.join(",")
                ),
            ));
        }
        let mut table = ObjectTable::default();
        // The object indices of each state so far, to catch one given twice.
        let mut seen: BTreeMap<(u64, u64), u64> = BTreeMap::new();
        for record in csv.records() {
            let record = record.map_err(|e| {
                let line = e.position().map(|p| p.line()).unwrap_or(0);
                bad(line, e.to_string())
            })?;
            let line = record.position().map(|p| p.line()).unwrap_or(0);
            let field = |i: usize| record.get(i).unwrap_or("");
            let frame = field(0).parse::<u64>().map_err(|_| {
                bad(
                    line,
                    format!("frame \"{}\" is not a non-negative integer", field(0)),
                )
            })?;
            let objects = table.states.entry(frame).or_default();
            // An empty state is a row without an object.
            if field(1).is_empty() && (2..8).all(|i| field(i).is_empty()) {
                continue;
            }
            let object = field(1).parse::<u64>().map_err(|_| {
                bad(
                    line,
                    format!("object \"{}\" is not a non-negative integer", field(1)),
                )
            })?;
            if let Some(first) = seen.insert((frame, object), line) {
                return Err(bad(
                    line,
                    format!(
                        "object {object} appears twice in the state of frame {frame} (first on line {first})"
                    ),
                ));
            }
            let mut corner = [0.0; 6];
            for (k, value) in corner.iter_mut().enumerate() {
                *value = field(k + 2)
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        bad(
                            line,
                            format!(
                                "{} \"{}\" is not a finite number",
                                OBJECT_COLUMNS[k + 2],
                                field(k + 2)
                            ),
                        )
                    })?;
            }
            let (min_m, max_m) = (
                DVec3::new(corner[0], corner[1], corner[2]),
                DVec3::new(corner[3], corner[4], corner[5]),
            );
            if min_m.cmpgt(max_m).any() {
                return Err(bad(
                    line,
                    format!(
                        "object {object}: a lower corner {min_m} above its upper corner {max_m}"
                    ),
                ));
            }
            objects.push((object, Solid { min_m, max_m }));
        }
        table.index();
        Ok(table)
    }

    /// Every state's objects, by its first frame.
    pub fn states(&self) -> &BTreeMap<u64, Vec<(u64, Solid)>> {
        &self.states
    }

    /// Adds a state from `first_frame` on.
    pub fn insert(&mut self, first_frame: u64, objects: Vec<(u64, Solid)>) {
        self.states.insert(first_frame, objects);
        self.index();
    }

    fn index(&mut self) {
        self.solids = (self.states.iter())
            .map(|(&f, objects)| (f, objects.iter().map(|(_, s)| *s).collect()))
            .collect();
    }

    /// Writes the table, states by first frame, objects in order.
    pub fn write(&self, mut out: impl Write) -> std::io::Result<()> {
        writeln!(out, "{}", OBJECT_COLUMNS.join(","))?;
        for (frame, objects) in &self.states {
            if objects.is_empty() {
                writeln!(out, "{frame},,,,,,,")?;
            }
            for (k, s) in objects {
                writeln!(
                    out,
                    "{frame},{k},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                    s.min_m.x, s.min_m.y, s.min_m.z, s.max_m.x, s.max_m.y, s.max_m.z
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_reads_back_as_written_and_gives_each_frame_its_state() {
        let mut table = ObjectTable::default();
        let solid = |x: f64| Solid {
            min_m: DVec3::new(x, 0.0, 0.0),
            max_m: DVec3::new(x + 0.5, 0.25, 0.75),
        };
        table.insert(0, vec![(0, solid(1.0))]);
        table.insert(50, vec![]);
        table.insert(75, vec![(0, solid(2.0)), (3, solid(-1.0))]);
        let mut bytes = Vec::new();
        table.write(&mut bytes).unwrap();
        let back = ObjectTable::from_reader(bytes.as_slice(), Path::new("objects.csv")).unwrap();
        assert_eq!(back, table);
        assert_eq!(back.at(49), &[solid(1.0)]);
        assert!(back.at(50).is_empty());
        assert_eq!(back.at(1000).len(), 2);
    }

    #[test]
    fn a_bad_row_is_named_by_its_line() {
        let text = "frame,object,min_x,min_y,min_z,max_x,max_y,max_z\n\
                    0,0,0,0,0,1,1,1\n\
                    0,1,0,0,x,1,1,1\n";
        let e = ObjectTable::from_reader(text.as_bytes(), Path::new("objects.csv")).unwrap_err();
        let message = e.to_string();
        assert!(
            message.contains("objects.csv") && message.contains('3'),
            "{message}"
        );
        assert!(message.contains("min_z \"x\""), "{message}");
        let flipped = "frame,object,min_x,min_y,min_z,max_x,max_y,max_z\n0,0,2,0,0,1,1,1\n";
        let e = ObjectTable::from_reader(flipped.as_bytes(), Path::new("o")).unwrap_err();
        assert!(e.to_string().contains("lower corner"), "{e}");
    }
}
