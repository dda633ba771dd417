//! What every configuration of the library reports when a value cannot be used.

/// A parameter that cannot be used: its field, dotted as in the TOML file
/// (`cue.flow.tolerance_px`), and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} {why}")]
pub struct InvalidParameter {
    pub field: String,
    pub why: String,
}

impl InvalidParameter {
    pub fn new(field: impl Into<String>, why: impl Into<String>) -> InvalidParameter {
        InvalidParameter {
            field: field.into(),
            why: why.into(),
        }
    }
}

/// Refuses the first `(field, value)` whose value is not a finite positive number.
pub fn positive(values: &[(&str, f64)]) -> Result<(), InvalidParameter> {
    match values.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        Some((field, v)) => Err(InvalidParameter::new(
            *field,
            format!("must be positive, not {v}"),
        )),
        None => Ok(()),
    }
}

/// Refuses a fraction outside (0, 1].
pub fn fraction<T: Into<f64> + std::fmt::Display + Copy>(
    field: &str,
    value: T,
) -> Result<(), InvalidParameter> {
    let v: f64 = value.into();
    if v > 0.0 && v <= 1.0 {
        Ok(())
    } else {
        Err(InvalidParameter::new(
            field,
            format!("must be in (0, 1], not {value}"),
        ))
    }
}

/// The values a numeric setting may take: an interval of the extended reals, each end
/// open or closed. NaN is in none; infinity only in one that is closed at `inf`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    low: f64,
    low_open: bool,
    high: f64,
    high_open: bool,
}

impl Range {
    /// `[low, high]`.
    pub const fn closed(low: f64, high: f64) -> Range {
        Range {
            low,
            low_open: false,
            high,
            high_open: false,
        }
    }

    /// `(low, high]`: a length, a variance, a duration.
    pub const fn above(low: f64, high: f64) -> Range {
        Range {
            low,
            low_open: true,
            high,
            high_open: false,
        }
    }

    /// `(low, high)`.
    pub const fn open(low: f64, high: f64) -> Range {
        Range {
            low,
            low_open: true,
            high,
            high_open: true,
        }
    }

    /// `(0, 1]`.
    pub const FRACTION: Range = Range::above(0.0, 1.0);
    /// `[0, 1]`.
    pub const UNIT: Range = Range::closed(0.0, 1.0);

    pub fn contains(&self, v: f64) -> bool {
        let above = if self.low_open {
            v > self.low
        } else {
            v >= self.low
        };
        let below = if self.high_open {
            v < self.high
        } else {
            v <= self.high
        };
        above && below
    }
}

impl std::fmt::Display for Range {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (open, close) = (
            if self.low_open { '(' } else { '[' },
            if self.high_open { ')' } else { ']' },
        );
        write!(f, "{open}{}, {}{close}", self.low, self.high)
    }
}

/// The ranges of one table of settings: `(prefix, [(field, range)])`, the prefix dotted
/// as in the TOML file (`""` for the top level, `"cue.flow"`).
pub type RangeTable = (&'static str, &'static [(&'static str, Range)]);

/// Checks every number in `settings` (a settings struct as TOML) against its range in
/// `tables`. A number whose field has no stated range is refused too, so that a new field
/// cannot be added without one; an array's elements are each checked against their
/// field's range.
pub fn check_ranges(settings: &toml::Value, tables: &[RangeTable]) -> Result<(), InvalidParameter> {
    walk_ranges(settings, "", None, tables)
}

/// [`check_ranges`] on `value`, the field `field` of the table `prefix` (`None`: the
/// top-level table itself).
fn walk_ranges(
    value: &toml::Value,
    prefix: &str,
    field: Option<&str>,
    tables: &[RangeTable],
) -> Result<(), InvalidParameter> {
    let dotted = |name: &str| match prefix {
        "" => name.to_owned(),
        p => format!("{p}.{name}"),
    };
    let range = |name: &str| {
        tables
            .iter()
            .filter(|(p, _)| *p == prefix)
            .flat_map(|(_, fields)| fields.iter())
            .find(|(n, _)| *n == name)
            .map(|(_, range)| *range)
            .ok_or_else(|| InvalidParameter::new(dotted(name), "has no stated range"))
    };
    let number = |v: &toml::Value| match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    };
    let refuse = |shown: String, v: f64, range: Range| {
        InvalidParameter::new(shown, format!("is {v}, outside its range {range}"))
    };
    match (value, field) {
        (toml::Value::Table(table), None) => table
            .iter()
            .try_for_each(|(name, v)| walk_ranges(v, prefix, Some(name), tables)),
        (toml::Value::Table(_), Some(name)) => walk_ranges(value, &dotted(name), None, tables),
        (toml::Value::Array(items), Some(name)) => {
            for (i, v) in items.iter().enumerate() {
                if let Some(x) = number(v) {
                    let r = range(name)?;
                    if !r.contains(x) {
                        return Err(refuse(format!("{}[{i}]", dotted(name)), x, r));
                    }
                }
            }
            Ok(())
        }
        (v, Some(name)) => match number(v) {
            Some(x) => {
                let r = range(name)?;
                if r.contains(x) {
                    Ok(())
                } else {
                    Err(refuse(dotted(name), x, r))
                }
            }
            None => Ok(()),
        },
        (_, None) => Ok(()),
    }
}

/// `#[serde(deserialize_with = "exact")]` for a fixed-length array: one of any other
/// length is refused, where serde's own arrays (through toml) drop extra elements without
/// a word, so that a 7-coefficient distortion would be read as its first 5.
pub fn exact<'de, D, T, const N: usize>(deserializer: D) -> Result<[T; N], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    let items: Vec<T> = serde::Deserialize::deserialize(deserializer)?;
    exact_len(items)
}

/// [`exact`] for a list of fixed-length arrays (polygon vertices).
pub fn exact_each<'de, D, T, const N: usize>(deserializer: D) -> Result<Vec<[T; N]>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    let rows: Vec<Vec<T>> = serde::Deserialize::deserialize(deserializer)?;
    rows.into_iter().map(exact_len).collect()
}

/// [`exact`] for an `M x N` matrix given as rows.
pub fn exact_rows<'de, D, T, const M: usize, const N: usize>(
    deserializer: D,
) -> Result<[[T; N]; M], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    let rows: Vec<Vec<T>> = serde::Deserialize::deserialize(deserializer)?;
    let rows = rows
        .into_iter()
        .map(exact_len)
        .collect::<Result<Vec<[T; N]>, D::Error>>()?;
    exact_len(rows)
}

fn exact_len<T, E: serde::de::Error, const N: usize>(items: Vec<T>) -> Result<[T; N], E> {
    let found = items.len();
    items.try_into().map_err(|_| {
        let expected = format!("an array of {N} elements");
        E::invalid_length(found, &expected.as_str())
    })
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    struct Arrays {
        #[serde(deserialize_with = "super::exact")]
        three: [f64; 3],
        #[serde(deserialize_with = "super::exact_each")]
        pairs: Vec<[f64; 2]>,
        #[serde(deserialize_with = "super::exact_rows")]
        matrix: [[f64; 2]; 2],
    }

    #[test]
    fn arrays_of_the_wrong_length_are_refused_not_cut() {
        let good = "three = [1, 2, 3]\npairs = [[1, 2]]\nmatrix = [[1, 0], [0, 1]]";
        let a: Arrays = toml::from_str(good).unwrap();
        assert_eq!(
            (a.three, a.pairs, a.matrix),
            ([1.0, 2.0, 3.0], vec![[1.0, 2.0]], [[1.0, 0.0], [0.0, 1.0]])
        );
        for (bad, found) in [
            (
                good.replace("[1, 2, 3]", "[1, 2, 3, 4]"),
                "invalid length 4, expected an array of 3",
            ),
            (good.replace("[1, 2, 3]", "[1, 2]"), "invalid length 2"),
            (
                good.replace("[[1, 2]]", "[[1, 2, 3]]"),
                "invalid length 3, expected an array of 2",
            ),
            (
                good.replace("[0, 1]]", "[0, 1], [0, 0]]"),
                "invalid length 3",
            ),
        ] {
            let e = toml::from_str::<Arrays>(&bad).unwrap_err().to_string();
            assert!(e.contains(found), "{bad}: {e}");
        }
    }
}
