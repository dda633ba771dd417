//! The points CSV that `cuetrack rig project` reads: world points, one per row.

use std::path::Path;

use glam::DVec3;

/// Reads `x,y,z` rows (metres). A first line with no number in it is a header; with a
/// header the columns named x, y and z are used (others are ignored), without one every
/// row must be exactly three numbers. Empty lines and `#` comments are skipped.
pub fn parse_points(text: &str, path: &Path) -> Result<Vec<DVec3>, String> {
    let mut points = Vec::new();
    let mut columns: Option<[usize; 3]> = None;
    let mut first = true;
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = trimmed.split(',').map(str::trim).collect();
        let number = |f: &str| f.parse::<f64>().ok().filter(|v| v.is_finite());
        if std::mem::take(&mut first) && fields.iter().all(|f| number(f).is_none()) {
            let find = |name: &str| fields.iter().position(|f| f.eq_ignore_ascii_case(name));
            match (find("x"), find("y"), find("z")) {
                (Some(x), Some(y), Some(z)) => columns = Some([x, y, z]),
                _ => {
                    return Err(format!(
                        "{} line {line_no}: the header must name columns x, y and z",
                        path.display()
                    ));
                }
            }
            continue;
        }
        let [xi, yi, zi] = match columns {
            Some(c) => c,
            None if fields.len() == 3 => [0, 1, 2],
            None => {
                return Err(format!(
                    "{} line {line_no}: expected 3 fields x,y,z, found {}",
                    path.display(),
                    fields.len()
                ));
            }
        };
        let get = |k: usize| fields.get(k).and_then(|f| number(f));
        match (get(xi), get(yi), get(zi)) {
            (Some(x), Some(y), Some(z)) => points.push(DVec3::new(x, y, z)),
            _ => {
                return Err(format!(
                    "{} line {line_no}: \"{trimmed}\" does not hold finite numbers x, y, z",
                    path.display()
                ));
            }
        }
    }
    if points.is_empty() {
        return Err(format!("{}: no points", path.display()));
    }
    Ok(points)
}
