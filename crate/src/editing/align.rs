//! Needleman-Wunsch alignment of two token sequences, for prompt refinement:
//! which token of the source each token of the extended prompt corresponds to.

/// For every target token, the index of its source counterpart, or None for
/// an inserted token. Match +1, mismatch −1, gap 0, as Prompt-to-Prompt scores it.
pub fn align_tokens(source: &[u32], target: &[u32]) -> Vec<Option<usize>> {
    let (n, m) = (source.len(), target.len());
    let mut score = vec![vec![0i32; m + 1]; n + 1];
    // 1 = from the left (target token inserted), 2 = from above (source token dropped), 3 = diagonal.
    let mut trace = vec![vec![0u8; m + 1]; n + 1];
    trace[0][1..].fill(1);
    for row in trace.iter_mut().skip(1) {
        row[0] = 2;
    }
    for i in 1..=n {
        for j in 1..=m {
            let left = score[i][j - 1];
            let up = score[i - 1][j];
            let diag = score[i - 1][j - 1] + if source[i - 1] == target[j - 1] { 1 } else { -1 };
            let best = left.max(up).max(diag);
            score[i][j] = best;
            // Ties prefer a diagonal match, so equal tokens pair up.
            trace[i][j] = if best == diag && source[i - 1] == target[j - 1] {
                3
            } else if best == left {
                1
            } else if best == up {
                2
            } else {
                3
            };
        }
    }
    let mut map = vec![None; m];
    let (mut i, mut j) = (n, m);
    while i > 0 || j > 0 {
        match trace[i][j] {
            3 => {
                if source[i - 1] == target[j - 1] {
                    map[j - 1] = Some(i - 1);
                }
                i -= 1;
                j -= 1;
            }
            1 => j -= 1,
            _ => i -= 1,
        }
    }
    map
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn insertion_at_the_end() {
        // [CLS] a person walks [SEP]  ->  [CLS] a person walks slowly [SEP]
        let map = align_tokens(&[101, 1, 2, 3, 102], &[101, 1, 2, 3, 9, 102]);
        assert_eq!(map, vec![Some(0), Some(1), Some(2), Some(3), None, Some(4)]);
    }

    #[test]
    fn insertion_in_the_middle() {
        // a person walks -> a tired old person walks
        let map = align_tokens(&[101, 1, 2, 3, 102], &[101, 1, 7, 8, 2, 3, 102]);
        assert_eq!(map, vec![Some(0), Some(1), None, None, Some(2), Some(3), Some(4)]);
    }

    #[test]
    fn identical_and_replaced() {
        assert_eq!(align_tokens(&[5, 6, 7], &[5, 6, 7]), vec![Some(0), Some(1), Some(2)]);
        // A replaced token has no counterpart: it keeps the target's own map.
        assert_eq!(align_tokens(&[5, 6, 7], &[5, 9, 7]), vec![Some(0), None, Some(2)]);
    }
}
