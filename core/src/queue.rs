//! A bucket queue: a priority queue for small integer keys, first in first out among
//! equal keys. It pops in exactly the order of a binary heap of `(key, sequence number)`
//! pairs, at O(1) a push and O(1) amortised a pop (a word of the occupancy bits is scanned
//! per 64 keys), where the heap's pushes and pops cost O(log n) comparisons: the region
//! growth's frontier is tens of thousands of surfels, nearly all of one key on a face.

use std::collections::VecDeque;

/// Bucket queue over keys `0..keys` (see the module documentation).
#[derive(Debug, Clone)]
pub(crate) struct BucketQueue<T> {
    buckets: Vec<VecDeque<T>>,
    /// One bit per bucket: set when the bucket is not empty.
    occupied: Vec<u64>,
    /// No bucket below this one is occupied.
    low: usize,
}

impl<T> BucketQueue<T> {
    /// An empty queue for keys `0..keys`.
    pub(crate) fn new(keys: usize) -> Self {
        BucketQueue {
            buckets: (0..keys).map(|_| VecDeque::new()).collect(),
            occupied: vec![0; keys.div_ceil(64)],
            low: keys,
        }
    }

    /// Queue `item` behind every item of its `key` (panics for a key out of range).
    pub(crate) fn push(&mut self, key: u32, item: T) {
        let k = key as usize;
        self.buckets[k].push_back(item);
        self.occupied[k / 64] |= 1 << (k % 64);
        self.low = self.low.min(k);
    }

    /// Put `item` back in front of every item of its `key`: undoes a [`Self::pop`] when
    /// the pops are undone in reverse order.
    pub(crate) fn push_front(&mut self, key: u32, item: T) {
        let k = key as usize;
        self.buckets[k].push_front(item);
        self.occupied[k / 64] |= 1 << (k % 64);
        self.low = self.low.min(k);
    }

    /// The smallest occupied key.
    pub(crate) fn min_key(&mut self) -> Option<u32> {
        let mut w = self.low / 64;
        while w < self.occupied.len() {
            // Bits below `low` are clear, so the word's lowest set bit is the minimum.
            let bits = self.occupied[w];
            if bits != 0 {
                self.low = w * 64 + bits.trailing_zeros() as usize;
                return Some(self.low as u32);
            }
            w += 1;
        }
        self.low = self.buckets.len();
        None
    }

    /// The first item of the smallest key, without removing it.
    pub(crate) fn peek(&mut self) -> Option<(u32, &T)> {
        let k = self.min_key()?;
        self.buckets[k as usize].front().map(|item| (k, item))
    }

    /// Remove and return the first item of the smallest key.
    pub(crate) fn pop(&mut self) -> Option<(u32, T)> {
        let k = self.min_key()? as usize;
        let item = self.buckets[k].pop_front().expect("occupied bucket");
        if self.buckets[k].is_empty() {
            self.occupied[k / 64] &= !(1 << (k % 64));
        }
        Some((k as u32, item))
    }

    /// Empty the queue (cost proportional to the occupied buckets, keeping their memory).
    pub(crate) fn clear(&mut self) {
        for w in 0..self.occupied.len() {
            let mut bits = self.occupied[w];
            while bits != 0 {
                self.buckets[w * 64 + bits.trailing_zeros() as usize].clear();
                bits &= bits - 1;
            }
            self.occupied[w] = 0;
        }
        self.low = self.buckets.len();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Rng;
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;

    /// Random pushes, front pushes of popped items and pops against a binary heap of
    /// `(key, sequence)`, where a front push takes a sequence number below every one
    /// given so far: the same items in the same order.
    #[test]
    fn pops_in_the_order_of_a_heap_of_key_and_sequence() {
        let mut rng = Rng(7);
        for round in 0..50 {
            let keys = rng.range(1, 300) as usize;
            let mut queue = BucketQueue::new(keys);
            let mut heap: BinaryHeap<Reverse<(u32, i64, u32)>> = BinaryHeap::new();
            let (mut back, mut front) = (0i64, 0i64);
            let mut popped: Vec<(u32, u32)> = Vec::new();
            for step in 0..2000u32 {
                match rng.range(0, 9) {
                    0..=4 => {
                        let key = rng.range(0, keys as i64 - 1) as u32;
                        queue.push(key, step);
                        heap.push(Reverse((key, back, step)));
                        back += 1;
                    }
                    5 if !popped.is_empty() => {
                        let (key, item) =
                            popped.swap_remove(rng.range(0, popped.len() as i64 - 1) as usize);
                        queue.push_front(key, item);
                        front -= 1;
                        heap.push(Reverse((key, front, item)));
                    }
                    6 => {
                        let want = heap.peek().map(|Reverse((k, _, i))| (*k, *i));
                        assert_eq!(queue.peek().map(|(k, &i)| (k, i)), want, "round {round}");
                    }
                    _ => {
                        let want = heap.pop().map(|Reverse((k, _, i))| (k, i));
                        let got = queue.pop();
                        assert_eq!(got, want, "round {round} step {step}");
                        popped.extend(got);
                    }
                }
            }
            queue.clear();
            assert_eq!(queue.pop(), None);
            queue.push(0, 1);
            assert_eq!(queue.pop(), Some((0, 1)));
        }
    }
}
