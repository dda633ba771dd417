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
