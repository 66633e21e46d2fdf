//! Shape arithmetic: element counts, contiguous strides, NumPy broadcasting.

use crate::backend::BroadcastLayout;
use crate::error::{Error, Result};

/// Number of elements of `shape` (1 for a scalar).
pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

/// Strides (elements) of a contiguous row-major array of `shape`.
pub fn contiguous_strides(shape: &[usize]) -> Vec<usize> {
    let mut strides = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        strides[i] = strides[i + 1] * shape[i + 1];
    }
    strides
}

/// The NumPy broadcast of two shapes (align right; each axis equal or 1).
pub fn broadcast_shapes(op: &'static str, a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
    let rank = a.len().max(b.len());
    let mut out = vec![0; rank];
    for i in 0..rank {
        let da = if i + a.len() >= rank {
            a[i + a.len() - rank]
        } else {
            1
        };
        let db = if i + b.len() >= rank {
            b[i + b.len() - rank]
        } else {
            1
        };
        out[i] = match (da, db) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => {
                return Err(Error::shape(
                    op,
                    format!("shapes {a:?} and {b:?} cannot be broadcast (axis {i}: {da} vs {db})"),
                ))
            }
        };
    }
    Ok(out)
}

/// Strides that read a contiguous `shape` as if broadcast to `target` (0 on repeated axes).
///
/// `shape` must broadcast to `target` (checked by the caller).
pub fn broadcast_strides(shape: &[usize], target: &[usize]) -> Vec<usize> {
    let own = contiguous_strides(shape);
    let lead = target.len() - shape.len();
    (0..target.len())
        .map(|i| {
            if i < lead || shape[i - lead] == 1 {
                0
            } else {
                own[i - lead]
            }
        })
        .collect()
}

/// The layout of a broadcast binary op of contiguous operands.
pub fn broadcast_layout(op: &'static str, a: &[usize], b: &[usize]) -> Result<BroadcastLayout> {
    let out_shape = broadcast_shapes(op, a, b)?;
    Ok(BroadcastLayout {
        lhs_strides: broadcast_strides(a, &out_shape),
        rhs_strides: broadcast_strides(b, &out_shape),
        out_shape,
    })
}

/// Checks that `shape` can be broadcast to `target` (NumPy rules, one direction).
pub fn check_broadcast_to(op: &'static str, shape: &[usize], target: &[usize]) -> Result<()> {
    let ok = shape.len() <= target.len()
        && shape
            .iter()
            .rev()
            .zip(target.iter().rev())
            .all(|(&s, &t)| s == t || s == 1);
    if ok {
        Ok(())
    } else {
        Err(Error::shape(
            op,
            format!("{shape:?} cannot be broadcast to {target:?}"),
        ))
    }
}

/// Splits `shape` around `axis` into (outer, len, inner) element counts.
pub fn split_at_axis(shape: &[usize], axis: usize) -> (usize, usize, usize) {
    (
        numel(&shape[..axis]),
        shape[axis],
        numel(&shape[axis + 1..]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broadcasting_follows_numpy() {
        assert_eq!(
            broadcast_shapes("t", &[3, 1, 5], &[4, 1]).unwrap(),
            vec![3, 4, 5]
        );
        assert_eq!(broadcast_shapes("t", &[], &[2, 2]).unwrap(), vec![2, 2]);
        let err = broadcast_shapes("add", &[3, 2], &[4])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("add") && err.contains("[3, 2]") && err.contains("[4]"),
            "{err}"
        );
        assert_eq!(broadcast_strides(&[4, 1], &[3, 4, 5]), vec![0, 1, 0]);
        assert_eq!(contiguous_strides(&[2, 3, 4]), vec![12, 4, 1]);
        assert!(check_broadcast_to("b", &[1, 3], &[2, 3]).is_ok());
        assert!(check_broadcast_to("b", &[2, 3], &[3]).is_err());
    }
}
