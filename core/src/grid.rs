//! `VoxelGrid`: a bit-packed occupancy grid, shared by every stage of the core.
//!
//! Voxel `(i, j, k)` is bit `i + nx * (j + ny * k)` (x fastest). Indices outside the
//! grid read as empty, so stages can look at neighbours without bounds checks.

use std::sync::atomic::{AtomicU64, Ordering};

/// A bit-packed boolean grid of shape `(nx, ny, nz)`, x fastest.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VoxelGrid {
    pub shape: [usize; 3],
    words: Vec<u64>,
}

impl VoxelGrid {
    /// An empty grid of the given shape.
    pub fn new(shape: [usize; 3]) -> Self {
        let n = shape[0] * shape[1] * shape[2];
        VoxelGrid {
            shape,
            words: vec![0; n.div_ceil(64)],
        }
    }

    /// A grid from its raw words (the layout of [`VoxelGrid::words`]): `None` unless
    /// there are exactly `ceil(nx ny nz / 64)` words and the bits past the last voxel are
    /// clear.
    pub fn from_words(shape: [usize; 3], words: Vec<u64>) -> Option<Self> {
        let n = shape[0].checked_mul(shape[1])?.checked_mul(shape[2])?;
        if words.len() != n.div_ceil(64) {
            return None;
        }
        if n % 64 != 0 && words.last().is_some_and(|w| w >> (n % 64) != 0) {
            return None;
        }
        Some(VoxelGrid { shape, words })
    }

    /// A grid from booleans laid out x fastest (`values.len() == nx * ny * nz`).
    pub fn from_bools(shape: [usize; 3], values: &[bool]) -> Self {
        assert_eq!(values.len(), shape[0] * shape[1] * shape[2]);
        let mut grid = VoxelGrid::new(shape);
        for (n, &v) in values.iter().enumerate() {
            if v {
                grid.words[n / 64] |= 1u64 << (n % 64);
            }
        }
        grid
    }

    /// The occupancy as booleans, x fastest.
    pub fn to_bools(&self) -> Vec<bool> {
        let n = self.len();
        (0..n)
            .map(|m| self.words[m / 64] >> (m % 64) & 1 == 1)
            .collect()
    }

    /// Number of voxels (set or not).
    pub fn len(&self) -> usize {
        self.shape[0] * self.shape[1] * self.shape[2]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn linear(&self, i: i64, j: i64, k: i64) -> Option<usize> {
        let [nx, ny, nz] = self.shape;
        if i < 0 || j < 0 || k < 0 || i as usize >= nx || j as usize >= ny || k as usize >= nz {
            return None;
        }
        Some(i as usize + nx * (j as usize + ny * k as usize))
    }

    /// Whether voxel `(i, j, k)` is set; `false` outside the grid.
    #[inline]
    pub fn get(&self, i: i64, j: i64, k: i64) -> bool {
        match self.linear(i, j, k) {
            Some(n) => self.words[n / 64] >> (n % 64) & 1 == 1,
            None => false,
        }
    }

    /// Set or clear voxel `(i, j, k)`; panics outside the grid.
    #[inline]
    pub fn set(&mut self, i: i64, j: i64, k: i64, value: bool) {
        let n = self
            .linear(i, j, k)
            .expect("VoxelGrid::set outside the grid");
        if value {
            self.words[n / 64] |= 1u64 << (n % 64);
        } else {
            self.words[n / 64] &= !(1u64 << (n % 64));
        }
    }

    /// Number of set voxels.
    pub fn count(&self) -> u64 {
        self.words.iter().map(|w| w.count_ones() as u64).sum()
    }

    /// This grid with `before[a]` empty layers added before index 0 and `after[a]`
    /// after the last index on each axis `a` (voxel `(i, j, k)` moves to
    /// `(i, j, k) + before`), copied row by row, 64 bits at a time.
    pub fn padded(&self, before: [usize; 3], after: [usize; 3]) -> VoxelGrid {
        let [nx, ny, nz] = self.shape;
        let shape: [usize; 3] = std::array::from_fn(|a| before[a] + self.shape[a] + after[a]);
        let mut out = VoxelGrid::new(shape);
        for k in 0..nz {
            for j in 0..ny {
                let from = nx * (j + ny * k);
                let to = before[0] + shape[0] * (j + before[1] + shape[1] * (k + before[2]));
                let mut done = 0;
                while done < nx {
                    let len = (nx - done).min(64);
                    let bits = read_bits(&self.words, from + done, len);
                    write_bits(&mut out.words, to + done, bits, len);
                    done += len;
                }
            }
        }
        out
    }

    /// The raw words, bit `n` of the grid being bit `n % 64` of word `n / 64`.
    pub fn words(&self) -> &[u64] {
        &self.words
    }

    /// The raw words, by value (see [`VoxelGrid::words`]).
    pub fn into_words(self) -> Vec<u64> {
        self.words
    }

    /// Mutable access to the raw words, for stages that fill whole runs at once.
    pub fn words_mut(&mut self) -> &mut [u64] {
        &mut self.words
    }
}

/// The `len <= 64` bits of `words` from linear bit `start` on, as the low bits of a word.
fn read_bits(words: &[u64], start: usize, len: usize) -> u64 {
    let (w, shift) = (start / 64, start % 64);
    let mut bits = words[w] >> shift;
    if shift != 0 && shift + len > 64 {
        bits |= words[w + 1] << (64 - shift);
    }
    if len < 64 {
        bits &= (1u64 << len) - 1;
    }
    bits
}

/// OR the low `len <= 64` bits of `bits` (the rest clear) into `words` from bit `start` on.
fn write_bits(words: &mut [u64], start: usize, bits: u64, len: usize) {
    let (w, shift) = (start / 64, start % 64);
    words[w] |= bits << shift;
    if shift != 0 && shift + len > 64 {
        words[w + 1] |= bits >> (64 - shift);
    }
}

/// A grid's words under construction by several threads at once: each writer ORs whole
/// runs of bits in; words shared by two writers (at the ends of their runs) stay exact
/// because every write is an atomic OR.
pub struct SharedWords {
    shape: [usize; 3],
    words: Vec<AtomicU64>,
}

impl SharedWords {
    pub fn new(shape: [usize; 3]) -> Self {
        let n = shape[0] * shape[1] * shape[2];
        SharedWords {
            shape,
            words: (0..n.div_ceil(64)).map(|_| AtomicU64::new(0)).collect(),
        }
    }

    /// OR the first `len` bits of `bits` (bit `m` is bit `m % 64` of `bits[m / 64]`; the
    /// bits past `len` must be clear) into the grid from linear bit `start` on.
    pub fn or_run(&self, start: usize, bits: &[u64], len: usize) {
        debug_assert!(start + len <= self.shape[0] * self.shape[1] * self.shape[2]);
        let (first, shift) = (start / 64, start % 64);
        for (m, &b) in bits[..len.div_ceil(64)].iter().enumerate() {
            if b == 0 {
                continue;
            }
            self.words[first + m].fetch_or(b << shift, Ordering::Relaxed);
            if shift != 0 && b >> (64 - shift) != 0 {
                self.words[first + m + 1].fetch_or(b >> (64 - shift), Ordering::Relaxed);
            }
        }
    }

    pub fn into_grid(self) -> VoxelGrid {
        VoxelGrid {
            shape: self.shape,
            words: self.words.into_iter().map(AtomicU64::into_inner).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bools_round_trip_and_count() {
        let shape = [3, 4, 5];
        let values: Vec<bool> = (0..60).map(|n| n % 7 == 0 || n % 5 == 1).collect();
        let grid = VoxelGrid::from_bools(shape, &values);
        assert_eq!(grid.to_bools(), values);
        assert_eq!(grid.count(), values.iter().filter(|&&v| v).count() as u64);
        // x fastest: voxel (1, 0, 0) is bit 1, voxel (0, 1, 0) is bit 3.
        assert_eq!(grid.get(1, 0, 0), values[1]);
        assert_eq!(grid.get(0, 1, 0), values[3]);
        assert_eq!(grid.get(0, 0, 1), values[12]);
    }

    #[test]
    fn padding_moves_every_voxel_by_the_layers_before() {
        // Rows longer than a word and of odd lengths, at offsets across word boundaries.
        for (shape, before, after) in [
            ([70, 3, 2], [1, 0, 2], [5, 1, 0]),
            ([5, 7, 3], [3, 2, 1], [0, 0, 3]),
            ([129, 2, 2], [63, 1, 1], [1, 1, 1]),
        ] {
            let values: Vec<bool> = (0..shape.iter().product::<usize>())
                .map(|n| n % 3 == 0 || n % 7 == 2)
                .collect();
            let grid = VoxelGrid::from_bools(shape, &values);
            let padded = grid.padded(before, after);
            let big: [usize; 3] = std::array::from_fn(|a| before[a] + shape[a] + after[a]);
            assert_eq!(padded.shape, big);
            assert_eq!(padded.count(), grid.count());
            for k in 0..shape[2] as i64 {
                for j in 0..shape[1] as i64 {
                    for i in 0..shape[0] as i64 {
                        let [bi, bj, bk] = before.map(|b| b as i64);
                        assert_eq!(padded.get(i + bi, j + bj, k + bk), grid.get(i, j, k));
                    }
                }
            }
            // Whole words: the bits past the last voxel stay clear.
            assert!(VoxelGrid::from_words(big, padded.words().to_vec()).is_some());
        }
    }

    #[test]
    fn words_round_trip_and_runs_at_any_offset() {
        let shape = [5, 7, 3];
        let mut want = VoxelGrid::new(shape);
        let shared = SharedWords::new(shape);
        // Runs of every length at every offset, overlapping word boundaries.
        for (start, len) in [(0usize, 5usize), (3, 64), (60, 9), (70, 35), (104, 1)] {
            let mut bits = vec![0u64; len.div_ceil(64)];
            for m in 0..len {
                if (m * 7 + start) % 3 != 0 {
                    bits[m / 64] |= 1 << (m % 64);
                    let n = (start + m) as i64;
                    let (i, j, k) = (n % 5, n / 5 % 7, n / 35);
                    want.set(i, j, k, true);
                }
            }
            shared.or_run(start, &bits, len);
        }
        let got = shared.into_grid();
        assert_eq!(got, want);
        let again = VoxelGrid::from_words(shape, got.words().to_vec()).unwrap();
        assert_eq!(again, want);
        assert!(VoxelGrid::from_words(shape, vec![0; 1]).is_none());
        assert!(VoxelGrid::from_words(shape, vec![0, u64::MAX]).is_none());
    }

    #[test]
    fn outside_reads_empty_and_set_clears() {
        let mut grid = VoxelGrid::new([2, 2, 2]);
        grid.set(1, 1, 1, true);
        assert!(grid.get(1, 1, 1));
        assert!(!grid.get(-1, 0, 0) && !grid.get(2, 0, 0) && !grid.get(0, 0, 5));
        grid.set(1, 1, 1, false);
        assert_eq!(grid.count(), 0);
    }
}
