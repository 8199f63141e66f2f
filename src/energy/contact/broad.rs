//! The broad phase: a uniform spatial hash of axis-aligned boxes.
//!
//! Every box is inserted into the cells it overlaps (cell edge `cell`); a query box collects the
//! ids stored in the cells it overlaps, each once, and keeps those whose boxes overlap it. With
//! cells about the size of a primitive, building and querying are linear in the number of
//! primitives. Swept boxes (a primitive's box at the start of a line search united with its
//! box at the trial's end, padded by `d̂`) make the candidate pairs of a whole line search.

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Aabb {
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

impl Aabb {
    /// The empty box.
    pub const EMPTY: Aabb = Aabb {
        lo: [f64::INFINITY; 3],
        hi: [f64::NEG_INFINITY; 3],
    };

    /// Grows the box to hold `p`.
    pub fn include(&mut self, p: &[f64; 3]) {
        for ((lo, hi), &p) in self.lo.iter_mut().zip(&mut self.hi).zip(p) {
            *lo = lo.min(p);
            *hi = hi.max(p);
        }
    }

    /// The union of two boxes.
    pub fn union(&self, o: &Aabb) -> Aabb {
        let mut b = *self;
        b.include(&o.lo);
        b.include(&o.hi);
        b
    }

    /// The box grown by `r` on every side.
    pub fn padded(&self, r: f64) -> Aabb {
        Aabb {
            lo: self.lo.map(|v| v - r),
            hi: self.hi.map(|v| v + r),
        }
    }

    /// Whether the boxes overlap (touching counts).
    pub fn overlaps(&self, o: &Aabb) -> bool {
        (0..3).all(|c| self.lo[c] <= o.hi[c] && o.lo[c] <= self.hi[c])
    }
}

/// Boxes beyond this many cells along one axis are not hashed: every query checks them.
const MAX_SPAN: i64 = 32;

/// A spatial hash of boxes in compressed rows: each (cell, box) entry goes to bucket
/// `hash(cell) mod buckets`, the buckets laid out one after another by a counting sort, so
/// building is two passes over the entries and a query reads contiguous ids. Cells that share
/// a bucket only cost extra overlap tests.
pub(crate) struct Grid {
    inv: f64,
    /// bucket `b` holds `ids[start[b]..start[b + 1]]`
    start: Vec<u32>,
    ids: Vec<u32>,
    boxes: Vec<Aabb>,
    /// boxes too large to hash: checked against every query
    large: Vec<u32>,
}

/// Which boxes a query has seen already (one per thread of queries).
pub(crate) struct Marks {
    seen: Vec<u32>,
    generation: u32,
}

fn bucket(cell: [i64; 3], buckets: usize) -> usize {
    let h = (cell[0] as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (cell[1] as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (cell[2] as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    ((h ^ (h >> 29)) % buckets as u64) as usize
}

impl Grid {
    /// A hash of `boxes` with cells of edge `cell` (> 0).
    pub fn new(boxes: Vec<Aabb>, cell: f64) -> Self {
        let inv = 1.0 / cell;
        let mut large = Vec::new();
        let ranges: Vec<Option<([i64; 3], [i64; 3])>> = boxes
            .iter()
            .enumerate()
            .map(|(id, b)| {
                // Empty (or NaN) boxes hold nothing.
                if (0..3).any(|c| b.lo[c].is_nan() || b.hi[c].is_nan() || b.lo[c] > b.hi[c]) {
                    return None;
                }
                let (lo, hi) = (key(&b.lo, inv), key(&b.hi, inv));
                if too_wide(&lo, &hi) {
                    large.push(id as u32);
                    return None;
                }
                Some((lo, hi))
            })
            .collect();
        let entries: usize = ranges
            .iter()
            .flatten()
            .map(|(lo, hi)| {
                (0..3)
                    .map(|c| (hi[c] - lo[c] + 1) as usize)
                    .product::<usize>()
            })
            .sum();
        let buckets = (2 * entries).max(1);
        let mut start = vec![0u32; buckets + 1];
        let each = |f: &mut dyn FnMut(usize, u32)| {
            for (id, r) in ranges.iter().enumerate() {
                let Some((lo, hi)) = r else { continue };
                for i in lo[0]..=hi[0] {
                    for j in lo[1]..=hi[1] {
                        for k in lo[2]..=hi[2] {
                            f(bucket([i, j, k], buckets), id as u32);
                        }
                    }
                }
            }
        };
        each(&mut |b, _| start[b + 1] += 1);
        for b in 0..buckets {
            start[b + 1] += start[b];
        }
        let mut fill = start.clone();
        let mut ids = vec![0u32; entries];
        each(&mut |b, id| {
            ids[fill[b] as usize] = id;
            fill[b] += 1;
        });
        Self {
            inv,
            start,
            ids,
            boxes,
            large,
        }
    }

    /// Fresh marks for queries of this grid.
    pub fn marks(&self) -> Marks {
        Marks {
            seen: vec![0; self.boxes.len()],
            generation: 0,
        }
    }

    /// The ids of stored boxes that overlap `q`, each once, into `out` (cleared first).
    pub fn query(&self, q: &Aabb, out: &mut Vec<u32>, marks: &mut Marks) {
        out.clear();
        marks.generation = marks.generation.wrapping_add(1);
        if marks.generation == 0 {
            marks.seen.fill(0);
            marks.generation = 1;
        }
        let g = marks.generation;
        let (lo, hi) = (key(&q.lo, self.inv), key(&q.hi, self.inv));
        let (stamp, boxes) = (&mut marks.seen, &self.boxes);
        let mut visit = |id: u32| {
            let s = &mut stamp[id as usize];
            if *s != g {
                *s = g;
                if boxes[id as usize].overlaps(q) {
                    out.push(id);
                }
            }
        };
        if too_wide(&lo, &hi) {
            for id in 0..boxes.len() as u32 {
                visit(id);
            }
            return;
        }
        let buckets = self.start.len() - 1;
        for i in lo[0]..=hi[0] {
            for j in lo[1]..=hi[1] {
                for k in lo[2]..=hi[2] {
                    let b = bucket([i, j, k], buckets);
                    for &id in &self.ids[self.start[b] as usize..self.start[b + 1] as usize] {
                        visit(id);
                    }
                }
            }
        }
        for &id in &self.large {
            visit(id);
        }
    }
}

/// The cell of `p`; coordinates beyond `i64`'s range of cells (a trial step that flung a
/// vertex to 1e300 m, or ±∞) saturate to its ends.
fn key(p: &[f64; 3], inv: f64) -> [i64; 3] {
    p.map(|v| (v * inv).floor() as i64)
}

/// Whether the cells `lo..=hi` span more than [`MAX_SPAN`] along an axis. Saturating: between
/// saturated keys `hi − lo` overflows `i64`, and a wrapped span once sent a query through
/// 2⁶⁴ cells.
fn too_wide(lo: &[i64; 3], hi: &[i64; 3]) -> bool {
    (0..3).any(|c| hi[c].saturating_sub(lo[c]) > MAX_SPAN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// A grid of `boxes` (cell 0.03) answers each of `queries` with exactly the boxes a scan
    /// of all of them finds.
    fn assert_queries_match_brute_force(boxes: &[Aabb], queries: &[Aabb]) {
        let grid = Grid::new(boxes.to_vec(), 0.03);
        let mut marks = grid.marks();
        let mut out = Vec::new();
        for q in queries {
            grid.query(q, &mut out, &mut marks);
            let mut got = out.clone();
            got.sort_unstable();
            let want: Vec<u32> = (0..boxes.len() as u32)
                .filter(|&i| boxes[i as usize].overlaps(q))
                .collect();
            assert_eq!(got, want, "{q:?}");
        }
    }

    /// The hash finds exactly the overlapping boxes that a scan of all pairs finds, small and
    /// large boxes alike.
    #[test]
    fn queries_match_brute_force() {
        let mut rng = StdRng::seed_from_u64(5);
        let boxes: Vec<Aabb> = (0..500)
            .map(|k| {
                let c = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0));
                let r = if k % 50 == 0 {
                    1.5
                } else {
                    rng.random_range(0.001..0.05)
                };
                Aabb {
                    lo: c.map(|v| v - r),
                    hi: c.map(|v| v + r),
                }
            })
            .collect();
        assert_queries_match_brute_force(&boxes, &boxes[..200]);
    }

    /// Boxes out at 1e300 m, reaching ±∞, or with a NaN corner — what a runaway trial step
    /// sweeps — are stored and queried like any other (NaN ones hold nothing), in bounded
    /// time: their cell keys saturate, and a span between saturated keys once wrapped to −1.
    #[test]
    fn boxes_beyond_the_cells_range_are_found_like_any_other() {
        // The span between the ends of i64's cells is wide, not −1.
        assert!(too_wide(&[i64::MIN; 3], &[i64::MAX; 3]));
        assert!(!too_wide(&[i64::MAX; 3], &[i64::MAX; 3]));
        let unit = |c: f64| Aabb {
            lo: [c - 0.01; 3],
            hi: [c + 0.01; 3],
        };
        let boxes = vec![
            unit(0.0),
            unit(1e300),
            unit(-1e300),
            Aabb {
                lo: [-1e300, 0.0, 0.0],
                hi: [1e300, 0.01, 0.01],
            },
            Aabb {
                lo: [f64::NEG_INFINITY; 3],
                hi: [f64::INFINITY; 3],
            },
            Aabb {
                lo: [0.0, f64::NAN, 0.0],
                hi: [0.01; 3],
            },
        ];
        assert_queries_match_brute_force(&boxes, &boxes);
    }
}
