//! Pictures of a run: a shaded PNG of the last frame and an animated GIF, drawn with plotters'
//! bitmap backend (painter's algorithm, orthographic camera framing the whole run).

use anyhow::{anyhow, Result};
use nalgebra::Vector3;
use optistep::energy::{Collider, Shape};
use plotters::prelude::*;
use std::path::Path;

const SIZE: (u32, u32) = (640, 480);

/// What is drawn besides the positions: the cloth's triangles (or the network's springs) and
/// the colliders.
pub struct Picture<'a> {
    pub triangles: &'a [[usize; 3]],
    pub lines: &'a [(usize, usize)],
    pub colliders: &'a [Collider],
}

/// Camera framing a set of frames from a fixed oblique direction.
pub struct Camera {
    center: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    w: Vector3<f64>,
    scale: f64,
}

impl Camera {
    pub fn framing(frames: &[Vec<f64>]) -> Self {
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for f in frames {
            for p in f.chunks_exact(3) {
                let p = Vector3::new(p[0], p[1], p[2]);
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        let center = (lo + hi) / 2.0;
        let w = Vector3::new(0.9, 0.8, 1.5).normalize(); // towards the eye
        let u = Vector3::y().cross(&w).normalize();
        let v = w.cross(&u);
        let extent = (hi - lo).norm().max(1e-6);
        let scale = 0.8 * f64::from(SIZE.1) / extent;
        Self {
            center,
            u,
            v,
            w,
            scale,
        }
    }

    fn project(&self, p: &Vector3<f64>) -> ((i32, i32), f64) {
        let r = p - self.center;
        let x = f64::from(SIZE.0) / 2.0 + self.scale * r.dot(&self.u);
        let y = f64::from(SIZE.1) / 2.0 - self.scale * r.dot(&self.v);
        ((x.round() as i32, y.round() as i32), r.dot(&self.w))
    }
}

struct Face {
    corners: [Vector3<f64>; 3],
    base: (f64, f64, f64),
    back: (f64, f64, f64),
    /// closed surfaces (colliders) show no back faces
    cull: bool,
    /// depth bias towards the eye, m: cloth lies a barrier gap above its colliders
    bias: f64,
}

fn collider_faces(
    colliders: &[Collider],
    time: f64,
    reach: f64,
    faces: &mut Vec<Face>,
    ground: &mut Vec<[Vector3<f64>; 4]>,
) {
    for c in colliders {
        let offset = c.offset(time);
        match &c.shape {
            Shape::Mesh(m) => {
                let v = m.vertices();
                let grey = (0.72, 0.72, 0.75);
                for t in m.triangles() {
                    faces.push(Face {
                        corners: t.map(|i| Vector3::from(v[i]) + offset),
                        base: grey,
                        back: grey,
                        cull: m.is_closed(),
                        bias: 0.0,
                    });
                }
            }
            &Shape::Plane { point, normal } => {
                let a = if normal.x.abs() < 0.9 {
                    Vector3::x()
                } else {
                    Vector3::y()
                };
                let t1 = normal.cross(&a).normalize() * reach;
                let t2 = normal.cross(&t1);
                let p = point + offset;
                ground.push([p + t1 + t2, p + t1 - t2, p - t1 - t2, p - t1 + t2]);
            }
            &Shape::Sphere { center, radius } => {
                let (nu, nv) = (24, 12);
                let at = |i: usize, j: usize| {
                    let (th, ph) = (
                        2.0 * std::f64::consts::PI * i as f64 / nu as f64,
                        std::f64::consts::PI * j as f64 / nv as f64,
                    );
                    center
                        + offset
                        + Vector3::new(ph.sin() * th.cos(), ph.cos(), ph.sin() * th.sin()) * radius
                };
                for i in 0..nu {
                    for j in 0..nv {
                        let (a, b, c2, d) =
                            (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
                        let grey = (0.72, 0.72, 0.75);
                        faces.push(Face {
                            corners: [a, b, c2],
                            base: grey,
                            back: grey,
                            cull: true,
                            bias: 0.0,
                        });
                        faces.push(Face {
                            corners: [a, c2, d],
                            base: grey,
                            back: grey,
                            cull: true,
                            bias: 0.0,
                        });
                    }
                }
            }
        }
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    cam: &Camera,
    positions: &[f64],
    pic: &Picture,
    time: f64,
    caption: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("cannot draw the preview: {e}");
    root.fill(&WHITE).map_err(err)?;
    let p = |i: usize| Vector3::new(positions[3 * i], positions[3 * i + 1], positions[3 * i + 2]);
    let (triangles, lines, colliders) = (pic.triangles, pic.lines, pic.colliders);
    let mut faces: Vec<Face> = triangles
        .iter()
        .map(|t| Face {
            corners: [p(t[0]), p(t[1]), p(t[2])],
            base: (0.27, 0.51, 0.71),
            back: (0.86, 0.55, 0.24),
            cull: false,
            bias: 0.02 * f64::from(SIZE.1) / cam.scale,
        })
        .collect();
    let mut ground = Vec::new();
    collider_faces(
        colliders,
        time,
        2.0 / cam.scale * f64::from(SIZE.1),
        &mut faces,
        &mut ground,
    );
    for q in &ground {
        let pts: Vec<(i32, i32)> = q.iter().map(|c| cam.project(c).0).collect();
        root.draw(&Polygon::new(pts, RGBColor(232, 232, 226).filled()))
            .map_err(err)?;
    }
    faces.sort_by(|a, b| {
        let depth = |f: &Face| {
            f.corners
                .iter()
                .map(|c| (c - cam.center).dot(&cam.w))
                .sum::<f64>()
                / 3.0
                + f.bias
        };
        depth(a).total_cmp(&depth(b))
    });
    let light = Vector3::new(0.3, 1.0, 0.5).normalize();
    for f in &faces {
        let n = (f.corners[1] - f.corners[0]).cross(&(f.corners[2] - f.corners[0]));
        let len = n.norm();
        if len < 1e-300 {
            continue;
        }
        let n = n / len;
        if f.cull && n.dot(&cam.w) < 0.0 {
            continue;
        }
        let (r, g, b) = if n.dot(&cam.w) >= 0.0 { f.base } else { f.back };
        let shade = 0.35 + 0.65 * n.dot(&light).abs();
        let color = RGBColor(
            (255.0 * r * shade) as u8,
            (255.0 * g * shade) as u8,
            (255.0 * b * shade) as u8,
        );
        let pts: Vec<(i32, i32)> = f.corners.iter().map(|c| cam.project(c).0).collect();
        root.draw(&Polygon::new(pts, color.filled())).map_err(err)?;
    }
    if triangles.is_empty() {
        for &(a, b) in lines {
            root.draw(&PathElement::new(
                vec![cam.project(&p(a)).0, cam.project(&p(b)).0],
                BLACK.stroke_width(2),
            ))
            .map_err(err)?;
        }
        for i in 0..positions.len() / 3 {
            root.draw(&Circle::new(
                cam.project(&p(i)).0,
                4,
                RGBColor(70, 130, 180).filled(),
            ))
            .map_err(err)?;
        }
    }
    root.draw(&Text::new(
        caption.to_string(),
        (10, 10),
        ("sans-serif", 16),
    ))
    .map_err(err)?;
    Ok(())
}

/// Writes a PNG of one frame.
pub fn png(
    path: &Path,
    cam: &Camera,
    positions: &[f64],
    pic: &Picture,
    time: f64,
    caption: &str,
) -> Result<()> {
    optistep::plot::register_font();
    let temp = partial(path);
    {
        let root = BitMapBackend::new(&temp, SIZE).into_drawing_area();
        draw(&root, cam, positions, pic, time, caption)?;
        root.present()
            .map_err(|e| anyhow!("cannot write {}: {e}", path.display()))?;
    }
    finish(&temp, path)
}

/// `.NAME.partial.EXT` beside `path`: the encoders go by the extension, so it stays last.
fn partial(path: &Path) -> std::path::PathBuf {
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let ext = path.extension().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!(".{stem}.partial.{ext}"))
}

/// Renames a finished picture into place.
fn finish(temp: &Path, path: &Path) -> Result<()> {
    std::fs::rename(temp, path).map_err(|e| {
        let _ = std::fs::remove_file(temp);
        anyhow!("cannot write {}: {e}", path.display())
    })
}

/// Writes an animated GIF of `frames` (time, positions), `delay_ms` apart.
pub fn gif(
    path: &Path,
    cam: &Camera,
    frames: &[(f64, Vec<f64>)],
    pic: &Picture,
    delay_ms: u32,
    name: &str,
) -> Result<()> {
    optistep::plot::register_font();
    let temp = partial(path);
    {
        let root = BitMapBackend::gif(&temp, SIZE, delay_ms)
            .map_err(|e| anyhow!("cannot create {}: {e}", path.display()))?
            .into_drawing_area();
        for (t, x) in frames {
            draw(&root, cam, x, pic, *t, &format!("{name}  t = {t:.3} s"))?;
            root.present()
                .map_err(|e| anyhow!("cannot write {}: {e}", path.display()))?;
        }
    }
    finish(&temp, path)
}
