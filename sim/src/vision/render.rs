//! Depth images by ray casting against the hand and object colliders.
//!
//! Each frame computes every hand and object collider's world AABB once. For each
//! camera the AABB is projected to a pixel rectangle, and only the pixels inside it
//! cast a ray at that collider: first against the AABB, then against the shape
//! itself with parry's `cast_ray`, bounded by the nearest hit so far (a z-buffer).
//! Colliders are visited front to back, so occluded ones are mostly rejected by the
//! cheap AABB test. The table top (z = 0, [`TABLE_HALF_EXTENTS`]) is intersected
//! analytically; the cameras sit above it, so it can only be a background.

use rapier3d::math::Vector;
use rapier3d::parry::bounding_volume::Aabb;
use rapier3d::parry::query::Ray;
use rapier3d::prelude::ColliderHandle;

use super::camera::CameraRays;
use crate::world::{GraspWorld, TABLE_HALF_EXTENTS};

/// What the ray of one pixel hit first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(u8)]
pub enum Segment {
    /// Nothing within the far clip distance.
    Background = 0,
    /// The table top.
    Table = 1,
    /// A hand collider.
    Hand = 2,
    /// An object collider.
    Object = 3,
}

/// One collider of the current frame with its world AABB.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FrameCollider {
    pub handle: ColliderHandle,
    pub aabb: Aabb,
    pub segment: Segment,
}

/// Collects the hand and object colliders of `world` with their world AABBs.
pub(crate) fn frame_colliders(world: &GraspWorld, out: &mut Vec<FrameCollider>) {
    out.clear();
    let hand = world
        .hand
        .colliders
        .iter()
        .flatten()
        .map(|&h| (h, Segment::Hand));
    let object = world.object_colliders.iter().map(|&h| (h, Segment::Object));
    for (handle, segment) in hand.chain(object) {
        if let Some(c) = world.physics.colliders.get(handle) {
            out.push(FrameCollider {
                handle,
                aabb: c.compute_aabb(),
                segment,
            });
        }
    }
}

/// A depth image: per-pixel depth along the optical axis (m) and what was hit.
#[derive(Clone, Debug, Default)]
pub(crate) struct DepthImage {
    pub depth: Vec<f32>,
    pub segment: Vec<Segment>,
}

/// Renders one camera into `image`; `order` is scratch for the visiting order.
pub(crate) fn render(
    world: &GraspWorld,
    cam: &CameraRays,
    colliders: &[FrameCollider],
    order: &mut Vec<(f32, usize)>,
    image: &mut DepthImage,
) {
    let cfg = &cam.config;
    let (w, h) = (cfg.width, cfg.height);
    image.depth.clear();
    image.segment.clear();
    // Background, then the table top where the ray meets it within the far plane.
    let [hx, hy, _] = TABLE_HALF_EXTENTS;
    for d in &cam.dirs {
        let (mut t, mut s) = (cfg.far, Segment::Background);
        if d.z < 0.0 {
            let tt = -cam.origin.z / d.z;
            let p = cam.origin + tt * *d;
            if tt < t && p.x.abs() <= hx && p.y.abs() <= hy {
                (t, s) = (tt, Segment::Table);
            }
        }
        image.depth.push(t);
        image.segment.push(s);
    }
    // Front to back by the AABB's nearest depth (ties by index: deterministic).
    order.clear();
    for (i, fc) in colliders.iter().enumerate() {
        let near = aabb_min_depth(&fc.aabb, cam);
        if near < cfg.far {
            order.push((near, i));
        }
    }
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for &(_, i) in order.iter() {
        let fc = &colliders[i];
        let Some((c0, c1, r0, r1)) = pixel_rect(&fc.aabb, cam) else {
            continue;
        };
        let Some(collider) = world.physics.colliders.get(fc.handle) else {
            continue;
        };
        let (shape, pose) = (collider.shape(), collider.position());
        for r in r0..r1 {
            for c in c0..c1 {
                let k = r * w + c;
                let best = image.depth[k];
                if !ray_meets_aabb(&fc.aabb, cam.origin, cam.dirs[k], cam.inv_dirs[k], best) {
                    continue;
                }
                let ray = Ray::new(cam.origin, cam.dirs[k]);
                if let Some(t) = shape.cast_ray(pose, &ray, best, true) {
                    if t < best {
                        image.depth[k] = t;
                        image.segment[k] = fc.segment;
                    }
                }
            }
        }
    }
    debug_assert_eq!(image.depth.len(), w * h);
}

/// Whether the ray `origin + t dir` meets `aabb` for some t in [0, `max_t`]:
/// parry's slab test (`Aabb::intersects_local_ray`), operation for operation, so
/// with the same answer, but with the reciprocals `inv = 1 / dir` computed once
/// per pixel instead of per test.
fn ray_meets_aabb(aabb: &Aabb, origin: Vector, dir: Vector, inv: Vector, max_t: f32) -> bool {
    let (mut t0, mut t1) = (0.0f32, max_t);
    for i in 0..3 {
        if dir[i] == 0.0 {
            if origin[i] < aabb.mins[i] || origin[i] > aabb.maxs[i] {
                return false;
            }
        } else {
            let near = (aabb.mins[i] - origin[i]) * inv[i];
            let far = (aabb.maxs[i] - origin[i]) * inv[i];
            let (near, far) = if near > far { (far, near) } else { (near, far) };
            t0 = t0.max(near);
            t1 = t1.min(far);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Smallest depth along the optical axis of any AABB corner (m).
fn aabb_min_depth(aabb: &Aabb, cam: &CameraRays) -> f32 {
    aabb.vertices()
        .iter()
        .map(|&v| (v - cam.origin).dot(cam.forward))
        .fold(f32::INFINITY, f32::min)
}

/// The half-open pixel rectangle (columns c0..c1, rows r0..r1) that contains the
/// projection of `aabb`; the whole image when a corner is behind the near plane;
/// `None` when it is empty.
fn pixel_rect(aabb: &Aabb, cam: &CameraRays) -> Option<(usize, usize, usize, usize)> {
    let (w, h) = (cam.config.width, cam.config.height);
    let (mut x0, mut x1, mut y0, mut y1) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    for v in aabb.vertices() {
        let Some((x, y)) = cam.project(v) else {
            return Some((0, w, 0, h));
        };
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    // Pixel c's centre is at c + 0.5: include every pixel whose centre may be inside.
    let clamp = |v: f32, n: usize| v.clamp(0.0, n as f32) as usize;
    let (c0, c1) = (clamp(x0.floor(), w), clamp(x1.ceil() + 1.0, w));
    let (r0, r1) = (clamp(y0.floor(), h), clamp(y1.ceil() + 1.0, h));
    (c0 < c1 && r0 < r1).then_some((c0, c1, r0, r1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rapier3d::parry::query::RayCast;

    #[test]
    fn slab_test_answers_exactly_as_parrys_ray_aabb_test() {
        // Random boxes and rays, with axis-parallel rays and rays starting on a box
        // face or inside it among them.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let v = |rng: &mut rand_chacha::ChaCha8Rng| {
            Vector::from(rng.random::<[f32; 3]>().map(|x| (x - 0.5) * 0.4))
        };
        let (mut hits, mut n) = (0, 0);
        for case in 0..20_000 {
            let (a, b) = (v(&mut rng), v(&mut rng));
            let aabb = Aabb::new(a.min(b), a.max(b));
            let mut origin = v(&mut rng) * 3.0;
            // Aimed near the box, so that about half the rays reach it within max_t.
            let u = Vector::from(rng.random::<[f32; 3]>()) * 1.2 - 0.1;
            let mut dir = aabb.mins + u * (aabb.maxs - aabb.mins) - origin;
            match case % 4 {
                1 => dir[case / 4 % 3] = 0.0,
                2 => origin[case / 4 % 3] = aabb.mins[case / 4 % 3],
                _ => {}
            }
            let max_t = rng.random::<f32>() * 2.0;
            let parry = aabb.intersects_local_ray(&Ray::new(origin, dir), max_t);
            let ours = ray_meets_aabb(&aabb, origin, dir, Vector::ONE / dir, max_t);
            assert_eq!(ours, parry, "case {case}");
            hits += parry as usize;
            n += 1;
        }
        assert!(hits > n / 10 && hits < n * 9 / 10, "{hits} of {n} rays hit");
    }
}
