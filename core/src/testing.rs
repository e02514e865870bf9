//! Test support shared by the modules' unit tests.

/// A small deterministic generator (xorshift64*), so random tests replay exactly.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// A value in `lo..=hi`.
    pub fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % ((hi - lo + 1) as u64)) as i64
    }

    /// A value in `lo..hi`.
    pub fn below(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % (hi - lo) as u64) as i64
    }

    /// Shuffle `v` in place (Fisher-Yates).
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = (self.next() % (i as u64 + 1)) as usize;
            v.swap(i, j);
        }
    }
}

/// Triangle meshes for the voxelisers' tests, and independent oracles on them (the
/// generalised winding number by direct sum, the distance to the surface).
pub mod meshes {
    use std::f64::consts::PI;

    /// Vertices and outward (counter-clockwise from outside) triangles.
    pub type Mesh = (Vec<[f64; 3]>, Vec<[u32; 3]>);

    fn sub(p: [f64; 3], q: [f64; 3]) -> [f64; 3] {
        [p[0] - q[0], p[1] - q[1], p[2] - q[2]]
    }

    /// UV sphere: `stacks * slices * 2 - 2 * slices` outward triangles.
    pub fn uv_sphere(c: [f64; 3], r: f64, stacks: usize, slices: usize) -> Mesh {
        let mut vertices = vec![[c[0], c[1], c[2] + r]];
        for s in 1..stacks {
            let th = PI * s as f64 / stacks as f64;
            for l in 0..slices {
                let ph = 2.0 * PI * l as f64 / slices as f64;
                vertices.push([
                    c[0] + r * th.sin() * ph.cos(),
                    c[1] + r * th.sin() * ph.sin(),
                    c[2] + r * th.cos(),
                ]);
            }
        }
        vertices.push([c[0], c[1], c[2] - r]);
        let ring = |s: usize, l: usize| (1 + (s - 1) * slices + l % slices) as u32;
        let bottom = vertices.len() as u32 - 1;
        let mut tris = Vec::new();
        for l in 0..slices {
            tris.push([0, ring(1, l), ring(1, l + 1)]);
            tris.push([bottom, ring(stacks - 1, l + 1), ring(stacks - 1, l)]);
        }
        for s in 1..stacks - 1 {
            for l in 0..slices {
                tris.push([ring(s, l), ring(s + 1, l), ring(s + 1, l + 1)]);
                tris.push([ring(s, l), ring(s + 1, l + 1), ring(s, l + 1)]);
            }
        }
        (vertices, tris)
    }

    pub fn merge(meshes: &[Mesh]) -> Mesh {
        let (mut vertices, mut tris) = (Vec::new(), Vec::new());
        for (v, t) in meshes {
            let base = vertices.len() as u32;
            vertices.extend_from_slice(v);
            tris.extend(t.iter().map(|t| t.map(|x| x + base)));
        }
        (vertices, tris)
    }

    pub fn flipped((v, t): Mesh) -> Mesh {
        (v, t.into_iter().map(|[a, b, c]| [a, c, b]).collect())
    }

    pub fn transformed((v, t): Mesh, rot: [[f64; 3]; 3], shift: [f64; 3]) -> Mesh {
        let v = v
            .iter()
            .map(|p| [0, 1, 2].map(|r| dot(rot[r], *p) + shift[r]))
            .collect();
        (v, t)
    }

    pub fn rotation(axis: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
        let l = dot(axis, axis).sqrt();
        let [x, y, z] = axis.map(|a| a / l);
        let (s, c) = angle.sin_cos();
        let t = 1.0 - c;
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    }

    pub fn cross(u: [f64; 3], v: [f64; 3]) -> [f64; 3] {
        [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ]
    }

    pub fn dot(u: [f64; 3], v: [f64; 3]) -> f64 {
        u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    }

    pub fn norm(u: [f64; 3]) -> f64 {
        dot(u, u).sqrt()
    }

    /// Generalised winding number (sum of signed solid angles, Van Oosterom-Strackee).
    pub fn winding_number((v, t): &Mesh, p: [f64; 3]) -> f64 {
        let mut total = 0.0;
        for tri in t {
            let [a, b, c] = tri.map(|x| sub(v[x as usize], p));
            let (la, lb, lc) = (norm(a), norm(b), norm(c));
            let num = dot(a, cross(b, c));
            let den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
            total += 2.0 * num.atan2(den);
        }
        total / (4.0 * PI)
    }

    /// Distance from `p` to the triangle `abc` (Ericson, closest point on triangle).
    pub fn tri_distance(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
        let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
        let at = |s: f64, t: f64| [0, 1, 2].map(|i| a[i] + s * ab[i] + t * ac[i]);
        let dist = |q: [f64; 3]| norm(sub(p, q));
        let (d1, d2) = (dot(ab, ap), dot(ac, ap));
        if d1 <= 0.0 && d2 <= 0.0 {
            return dist(a);
        }
        let bp = sub(p, b);
        let (d3, d4) = (dot(ab, bp), dot(ac, bp));
        if d3 >= 0.0 && d4 <= d3 {
            return dist(b);
        }
        let vc = d1 * d4 - d3 * d2;
        if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            return dist(at(d1 / (d1 - d3), 0.0));
        }
        let cp = sub(p, c);
        let (d5, d6) = (dot(ab, cp), dot(ac, cp));
        if d6 >= 0.0 && d5 <= d6 {
            return dist(c);
        }
        let vb = d5 * d2 - d1 * d6;
        if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            return dist(at(0.0, d2 / (d2 - d6)));
        }
        let va = d3 * d6 - d5 * d4;
        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
            let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
            return dist([0, 1, 2].map(|i| b[i] + w * (c[i] - b[i])));
        }
        let den = 1.0 / (va + vb + vc);
        dist(at(vb * den, vc * den))
    }

    pub fn surface_distance((v, t): &Mesh, p: [f64; 3]) -> f64 {
        t.iter()
            .map(|tri| {
                let [a, b, c] = tri.map(|x| v[x as usize]);
                tri_distance(p, a, b, c)
            })
            .fold(f64::INFINITY, f64::min)
    }
}
