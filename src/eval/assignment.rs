//! Minimum-cost assignment with forbidden pairs, as py-motmetrics solves it.
//!
//! motmetrics (`lap.add_expensive_edges`) replaces forbidden entries with a cost so large
//! that one forbidden pair costs more than any set of allowed ones, solves the rectangular
//! assignment, then drops forbidden pairs. The result is a maximum-cardinality matching of
//! allowed pairs, and among those the one of least total cost. We do the same, with the
//! shortest-augmenting-path Hungarian method.

/// Pairs `(row, col)` of a minimum-cost assignment; `None` entries are forbidden.
/// The result is sorted by row.
pub fn min_cost_assignment(costs: &[Vec<Option<f64>>]) -> Vec<(usize, usize)> {
    let rows = costs.len();
    let cols = costs.first().map_or(0, Vec::len);
    if rows == 0 || cols == 0 {
        return Vec::new();
    }
    let valid_max = costs
        .iter()
        .flatten()
        .flatten()
        .fold(f64::NEG_INFINITY, |m, c| m.max(c.abs()));
    if valid_max == f64::NEG_INFINITY {
        return Vec::new();
    }
    let r = rows.min(cols) as f64;
    let c = valid_max + 1.0;
    let large = 2.0 * r * c + 1.0;
    let dense = |i: usize, j: usize| costs[i][j].unwrap_or(large);
    // The solver wants rows <= cols; transpose otherwise.
    let pairs = if rows <= cols {
        hungarian(rows, cols, dense)
    } else {
        hungarian(cols, rows, |i, j| dense(j, i))
            .into_iter()
            .map(|(j, i)| (i, j))
            .collect()
    };
    let mut kept: Vec<(usize, usize)> = pairs
        .into_iter()
        .filter(|&(i, j)| costs[i][j].is_some())
        .collect();
    kept.sort_unstable();
    kept
}

/// Hungarian method (shortest augmenting paths with potentials) for `n <= m`:
/// assigns every row to a distinct column at minimum total cost.
fn hungarian(n: usize, m: usize, cost: impl Fn(usize, usize) -> f64) -> Vec<(usize, usize)> {
    // 1-based arrays with a virtual column 0, as in the classic formulation.
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; m + 1];
    let mut row_of_col = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        row_of_col[0] = i;
        let mut j0 = 0;
        let mut min_to = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = row_of_col[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=m {
                if !used[j] {
                    let reduced = cost(i0 - 1, j - 1) - u[i0] - v[j];
                    if reduced < min_to[j] {
                        min_to[j] = reduced;
                        way[j] = j0;
                    }
                    if min_to[j] < delta {
                        delta = min_to[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[row_of_col[j]] += delta;
                    v[j] -= delta;
                } else {
                    min_to[j] -= delta;
                }
            }
            j0 = j1;
            if row_of_col[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            row_of_col[j0] = row_of_col[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    (1..=m)
        .filter(|&j| row_of_col[j] != 0)
        .map(|j| (row_of_col[j] - 1, j - 1))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn brute_force(costs: &[Vec<Option<f64>>]) -> (usize, f64) {
        // Best (cardinality, -cost) over all partial injections rows -> cols.
        fn go(
            i: usize,
            costs: &[Vec<Option<f64>>],
            used: &mut Vec<bool>,
            best: &mut (usize, f64),
            k: usize,
            total: f64,
        ) {
            if i == costs.len() {
                if k > best.0 || (k == best.0 && total < best.1 - 1e-12) {
                    *best = (k, total);
                }
                return;
            }
            go(i + 1, costs, used, best, k, total);
            for j in 0..costs[i].len() {
                if let Some(c) = costs[i][j]
                    && !used[j]
                {
                    used[j] = true;
                    go(i + 1, costs, used, best, k + 1, total + c);
                    used[j] = false;
                }
            }
        }
        let mut best = (0, 0.0);
        go(
            0,
            costs,
            &mut vec![false; costs[0].len()],
            &mut best,
            0,
            0.0,
        );
        best
    }

    #[test]
    fn matches_brute_force_on_random_problems() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..300 {
            let rows = rng.random_range(1..6);
            let cols = rng.random_range(1..6);
            let costs: Vec<Vec<Option<f64>>> = (0..rows)
                .map(|_| {
                    (0..cols)
                        .map(|_| rng.random_bool(0.6).then(|| rng.random_range(0.0..2.0)))
                        .collect()
                })
                .collect();
            let pairs = min_cost_assignment(&costs);
            let total: f64 = pairs.iter().map(|&(i, j)| costs[i][j].unwrap()).sum();
            let (k, best) = brute_force(&costs);
            assert_eq!(pairs.len(), k, "{costs:?}");
            assert!((total - best).abs() < 1e-9, "{costs:?}: {total} vs {best}");
        }
    }
}
