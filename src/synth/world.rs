//! A procedural world along a route: a street (asphalt with lane markings, kerbs and sidewalks,
//! building blocks with windowed facades, parked cars, poles and trees) or a hall for a ground
//! robot (a tiled floor, block walls, crates and shelves). Everything is a
//! function of world coordinates, so any view of it is consistent (the ground truth of flow and
//! depth is exact).

use nalgebra::{Point3, Vector3};

use super::noise::{fbm2, hash3};
use super::trajectory::Route;
use crate::geometry::rng::SplitMix64;

/// Surface kinds, for texturing and masks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// Road, sidewalk and verge (z = 0).
    Ground,
    /// Building facade or roof.
    Facade,
    /// Car body.
    Car,
    /// Pole or trunk.
    Pole,
    /// Tree crown.
    Foliage,
    /// Traffic sign board.
    Sign,
    /// A hall's block wall.
    Wall,
    /// A crate or shelf in a hall.
    Crate,
}

/// What the world is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scene {
    /// A street for a car.
    #[default]
    Street,
    /// A hall for a ground robot: a tiled floor, block walls, crates and shelves.
    Hall,
}

/// An oriented box standing on (or above) the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneBox {
    /// Centre of the footprint, world metres.
    pub centre: Point3<f64>,
    /// Half extents along the box's own x (along the road), y, z axes.
    pub half: Vector3<f64>,
    /// Yaw of the box's x axis.
    pub yaw: f64,
    /// What it is.
    pub material: Material,
    /// Per-object appearance seed.
    pub tint: f32,
}

/// Distance from the road centreline on a raster, with the arc length of the nearest route
/// point (for dashed markings).
#[derive(Debug, Clone)]
struct RoadField {
    origin: (f64, f64),
    cell: f64,
    cols: usize,
    rows: usize,
    distance: Vec<f32>,
    arc: Vec<f32>,
    side: Vec<i8>,
}

/// The generated world.
#[derive(Debug, Clone)]
pub struct World {
    /// Seed of everything.
    pub seed: u64,
    /// Half width of the carriageway, metres.
    pub road_half_width: f64,
    /// Sidewalk width, metres.
    pub sidewalk_width: f64,
    /// Objects.
    pub boxes: Vec<SceneBox>,
    /// Direction towards the sun (unit, z up).
    pub sun: Vector3<f64>,
    /// Cross roads: where they meet the route and the route's direction there.
    pub crossings: Vec<Crossing>,
    /// Street or hall.
    pub scene: Scene,
    field: RoadField,
}

/// A straight cross road, perpendicular to the route where it meets it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    /// Where its centreline meets the route's, world metres.
    pub x: f64,
    /// Where its centreline meets the route's, world metres.
    pub y: f64,
    /// The route's heading there, radians.
    pub yaw: f64,
}

/// How far a cross road reaches on either side of the route, metres.
const CROSS_ROAD_LENGTH: f64 = 80.0;

const FIELD_RADIUS: f64 = 40.0;

/// How far a hall's walls and crates stand from the robot's route at least, metres.
pub const HALL_CLEARANCE: f64 = 0.6;
/// How far a hall's walls stand from the robot's route at least, metres.
pub const HALL_WALL_CLEARANCE: f64 = 1.0;

/// Whether two boxes' footprints (rectangles on the ground) meet, 10 cm apart or closer: a
/// sample of each one's outline and inside falls in the other's.
fn footprints_meet(a: &SceneBox, b: &SceneBox) -> bool {
    let inside = |o: &SceneBox, x: f64, y: f64| {
        let (c, s) = (o.yaw.cos(), o.yaw.sin());
        let (dx, dy) = (x - o.centre.x, y - o.centre.y);
        (dx * c + dy * s).abs() < o.half.x + 0.1 && (-dx * s + dy * c).abs() < o.half.y + 0.1
    };
    let samples = |o: &SceneBox| {
        let (c, s) = (o.yaw.cos(), o.yaw.sin());
        let o = *o;
        (0..5).flat_map(move |i| {
            (0..5).map(move |j| {
                let (lx, ly) = ((i as f64 / 2.0 - 1.0) * o.half.x, (j as f64 / 2.0 - 1.0) * o.half.y);
                (o.centre.x + c * lx - s * ly, o.centre.y + s * lx + c * ly)
            })
        })
    };
    samples(b).any(|(x, y)| inside(a, x, y)) || samples(a).any(|(x, y)| inside(b, x, y))
}

impl RoadField {
    fn build(route: &Route) -> Self {
        // Route samples every metre.
        let mut samples = Vec::new();
        let mut arc = 0.0;
        let states = route.states();
        let mut last = states[0];
        samples.push((last.x, last.y, last.yaw, 0.0));
        for s in &states[1..] {
            let d = ((s.x - last.x).powi(2) + (s.y - last.y).powi(2)).sqrt();
            if d >= 1.0 {
                arc += d;
                samples.push((s.x, s.y, s.yaw, arc));
                last = *s;
            }
        }
        let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
        for (x, y, _, _) in &samples {
            lo = (lo.0.min(*x), lo.1.min(*y));
            hi = (hi.0.max(*x), hi.1.max(*y));
        }
        let cell = 0.5;
        let origin = (lo.0 - FIELD_RADIUS - 10.0, lo.1 - FIELD_RADIUS - 10.0);
        let cols = ((hi.0 - origin.0 + FIELD_RADIUS + 10.0) / cell) as usize + 1;
        let rows = ((hi.1 - origin.1 + FIELD_RADIUS + 10.0) / cell) as usize + 1;
        let mut distance = vec![FIELD_RADIUS as f32; cols * rows];
        let mut arcs = vec![0.0f32; cols * rows];
        let mut side = vec![0i8; cols * rows];
        let r = (FIELD_RADIUS / cell) as isize;
        for &(x, y, yaw, a) in &samples {
            let (cx, cy) = (((x - origin.0) / cell) as isize, ((y - origin.1) / cell) as isize);
            let (nx, ny) = (-yaw.sin(), yaw.cos());
            for j in (cy - r).max(0)..(cy + r).min(rows as isize) {
                for i in (cx - r).max(0)..(cx + r).min(cols as isize) {
                    let (px, py) = (origin.0 + (i as f64 + 0.5) * cell, origin.1 + (j as f64 + 0.5) * cell);
                    let d = ((px - x).powi(2) + (py - y).powi(2)).sqrt() as f32;
                    let k = j as usize * cols + i as usize;
                    if d < distance[k] {
                        distance[k] = d;
                        arcs[k] = a as f32;
                        side[k] = if (px - x) * nx + (py - y) * ny >= 0.0 { 1 } else { -1 };
                    }
                }
            }
        }
        RoadField { origin, cell, cols, rows, distance, arc: arcs, side }
    }

    /// (distance to the centreline, arc length, side) at a world point, bilinear in distance.
    fn at(&self, x: f64, y: f64) -> (f64, f64, i8) {
        let fx = (x - self.origin.0) / self.cell - 0.5;
        let fy = (y - self.origin.1) / self.cell - 0.5;
        if fx < 0.0 || fy < 0.0 || fx >= (self.cols - 1) as f64 || fy >= (self.rows - 1) as f64 {
            return (FIELD_RADIUS, 0.0, 1);
        }
        let (i, j) = (fx as usize, fy as usize);
        let (tx, ty) = ((fx - i as f64) as f32, (fy - j as f64) as f32);
        let k = j * self.cols + i;
        let d = &self.distance;
        let top = d[k] * (1.0 - tx) + d[k + 1] * tx;
        let bottom = d[k + self.cols] * (1.0 - tx) + d[k + self.cols + 1] * tx;
        let nearest = if tx < 0.5 {
            if ty < 0.5 {
                k
            } else {
                k + self.cols
            }
        } else if ty < 0.5 {
            k + 1
        } else {
            k + self.cols + 1
        };
        ((top * (1.0 - ty) + bottom * ty) as f64, self.arc[nearest] as f64, self.side[nearest])
    }
}

impl World {
    /// Generates a street along `route`.
    pub fn generate(route: &Route, seed: u64) -> Self {
        Self::generate_with(route, seed, false)
    }

    /// As [`World::generate`], with cross roads every 120–220 m when `intersections` (their
    /// own random stream: the rest of the world stays as without them, less the buildings
    /// that would stand on them).
    pub fn generate_with(route: &Route, seed: u64, intersections: bool) -> Self {
        let mut rng = SplitMix64::new(seed ^ 0x0077_6f72_6c64);
        let road_half_width = 5.0 + 2.0 * rng.unit();
        let sidewalk_width = 2.0 + 1.5 * rng.unit();
        let field = RoadField::build(route);
        let sun_az = rng.unit() * std::f64::consts::TAU;
        let sun_el = 0.3 + 0.8 * rng.unit();
        let sun = Vector3::new(sun_el.cos() * sun_az.cos(), sun_el.cos() * sun_az.sin(), sun_el.sin());
        let crossings = if intersections { crossings_along(route, seed) } else { Vec::new() };
        let scene = Scene::Street;
        let mut world =
            World { seed, road_half_width, sidewalk_width, boxes: Vec::new(), sun, crossings, scene, field };
        world.place_objects(route, &mut rng);
        world.place_signs();
        world
    }

    /// A hall around a ground robot's `route`: a tiled floor, with block walls (2–6 m long,
    /// 2.5–3.5 m high) and crates and shelves scattered over it on the hall's grid, clear of the
    /// route ([`HALL_WALL_CLEARANCE`], [`HALL_CLEARANCE`]), lit from high above.
    pub fn generate_hall(route: &Route, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed ^ 0x0000_6861_6c6c);
        let field = RoadField::build(route);
        let sun_az = rng.unit() * std::f64::consts::TAU;
        let sun_el = 1.2 + 0.3 * rng.unit();
        let sun = Vector3::new(sun_el.cos() * sun_az.cos(), sun_el.cos() * sun_az.sin(), sun_el.sin());
        let mut world = World {
            seed,
            road_half_width: 0.0,
            sidewalk_width: 0.0,
            boxes: Vec::new(),
            sun,
            crossings: Vec::new(),
            scene: Scene::Hall,
            field,
        };
        world.place_hall_objects(route, &mut rng);
        world
    }

    /// Walls (one per 12 m² of the route's surroundings) and crates and shelves (one per 4 m²)
    /// at random places, each kept where it leaves the route clear and overlaps nothing placed.
    fn place_hall_objects(&mut self, route: &Route, rng: &mut SplitMix64) {
        let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
        for s in route.states() {
            lo = (lo.0.min(s.x), lo.1.min(s.y));
            hi = (hi.0.max(s.x), hi.1.max(s.y));
        }
        let margin = 8.0;
        let (w, h) = (hi.0 - lo.0 + 2.0 * margin, hi.1 - lo.1 + 2.0 * margin);
        let grid = rng.unit() * std::f64::consts::FRAC_PI_2;
        for (count, wall) in [((w * h / 12.0) as usize, true), ((w * h / 4.0) as usize, false)] {
            for _ in 0..count {
                let (x, y) = (lo.0 - margin + w * rng.unit(), lo.1 - margin + h * rng.unit());
                let yaw = grid + if rng.unit() < 0.5 { 0.0 } else { std::f64::consts::FRAC_PI_2 };
                let b = if wall {
                    SceneBox {
                        centre: Point3::new(x, y, 0.0),
                        half: Vector3::new(1.0 + 2.0 * rng.unit(), 0.1, 1.25 + 0.5 * rng.unit()),
                        yaw,
                        material: Material::Wall,
                        tint: rng.unit() as f32,
                    }
                } else {
                    let size = 0.15 + 0.25 * rng.unit();
                    let tall = rng.unit() < 0.3;
                    SceneBox {
                        centre: Point3::new(x, y, 0.0),
                        half: Vector3::new(size, size, if tall { 0.6 + 0.4 * rng.unit() } else { size }),
                        yaw: yaw + 0.3 * (rng.unit() - 0.5),
                        material: Material::Crate,
                        tint: rng.unit() as f32,
                    }
                };
                let clearance = if wall { HALL_WALL_CLEARANCE } else { HALL_CLEARANCE };
                if self.footprint_clear(&b, clearance) && !self.boxes.iter().any(|o| footprints_meet(o, &b)) {
                    self.boxes.push(b);
                }
            }
        }
    }

    /// A traffic sign on a pole at each side of the route, 3 m before each cross road, facing
    /// the approaching camera.
    fn place_signs(&mut self) {
        let lateral = self.road_half_width + 0.6;
        let before = self.road_half_width + self.sidewalk_width + 3.0;
        let mut signs = Vec::new();
        for c in &self.crossings {
            let (tx, ty, nx, ny) = (c.yaw.cos(), c.yaw.sin(), -c.yaw.sin(), c.yaw.cos());
            for side in [1.0, -1.0] {
                let (x, y) = (c.x - tx * before + side * nx * lateral, c.y - ty * before + side * ny * lateral);
                let pole = |half: Vector3<f64>, z: f64, material| SceneBox {
                    centre: Point3::new(x, y, z),
                    half,
                    yaw: c.yaw,
                    material,
                    tint: 0.5,
                };
                signs.push(pole(Vector3::new(0.05, 0.05, 1.2), 0.0, Material::Pole));
                signs.push(pole(Vector3::new(0.03, 0.45, 0.45), 2.0, Material::Sign));
            }
        }
        self.boxes.extend(signs);
    }

    /// Position across the nearest cross road whose corridor holds `(x, y)`: the distance from
    /// its centreline (along the route's direction) and along it; `None` off every cross road.
    pub(crate) fn cross_road(&self, x: f64, y: f64, half_width: f64) -> Option<(f64, f64)> {
        self.crossings.iter().find_map(|c| {
            let (tx, ty) = (c.yaw.cos(), c.yaw.sin());
            let (dx, dy) = (x - c.x, y - c.y);
            let across = dx * tx + dy * ty;
            let along = -dx * ty + dy * tx;
            (across.abs() < half_width && along.abs() < CROSS_ROAD_LENGTH).then_some((across.abs(), along))
        })
    }

    fn footprint_clear(&self, b: &SceneBox, clearance: f64) -> bool {
        let (c, s) = (b.yaw.cos(), b.yaw.sin());
        for fx in [-1.0, -0.5, 0.0, 0.5, 1.0] {
            for fy in [-1.0, -0.5, 0.0, 0.5, 1.0] {
                let (lx, ly) = (fx * b.half.x, fy * b.half.y);
                let (x, y) = (b.centre.x + c * lx - s * ly, b.centre.y + s * lx + c * ly);
                if self.field.at(x, y).0 < clearance
                    || self.cross_road(x, y, self.road_half_width + self.sidewalk_width + 1.0).is_some()
                {
                    return false;
                }
            }
        }
        true
    }

    fn overlaps(&self, b: &SceneBox) -> bool {
        let r = b.half.x.hypot(b.half.y);
        self.boxes.iter().any(|o| {
            let ro = o.half.x.hypot(o.half.y);
            (o.centre.x - b.centre.x).hypot(o.centre.y - b.centre.y) < 0.8 * (r + ro)
        })
    }

    fn place_objects(&mut self, route: &Route, rng: &mut SplitMix64) {
        let states = route.states();
        let total = route.length();
        let mut arc = 0.0;
        let mut next_building = [0.0f64, 0.0];
        let mut next_small = 0.0;
        let mut last = states[0];
        let edge = self.road_half_width + self.sidewalk_width;
        for s in states {
            arc += (s.x - last.x).hypot(s.y - last.y);
            last = *s;
            let (nx, ny) = (-s.yaw.sin(), s.yaw.cos());
            for (k, side) in [(0usize, 1.0f64), (1, -1.0)] {
                if arc < next_building[k] {
                    continue;
                }
                let width = 8.0 + 14.0 * rng.unit();
                next_building[k] = arc + width + 1.0 + 6.0 * rng.unit();
                if rng.unit() < 0.15 {
                    continue; // a gap between blocks
                }
                let depth = 8.0 + 10.0 * rng.unit();
                let height = 5.0 + 25.0 * rng.unit().powi(2);
                let lateral = edge + 0.5 + 4.0 * rng.unit() + depth / 2.0;
                let b = SceneBox {
                    centre: Point3::new(s.x + side * nx * lateral, s.y + side * ny * lateral, 0.0),
                    half: Vector3::new(width / 2.0, depth / 2.0, height / 2.0),
                    yaw: s.yaw,
                    material: Material::Facade,
                    tint: rng.unit() as f32,
                };
                if self.footprint_clear(&b, edge) && !self.overlaps(&b) {
                    self.boxes.push(b);
                }
            }
            if arc >= next_small && arc < total {
                next_small = arc + 6.0 + 8.0 * rng.unit();
                let side = if rng.unit() < 0.5 { 1.0 } else { -1.0 };
                let kind = rng.unit();
                let (half, lateral, material, z) = if kind < 0.45 {
                    (Vector3::new(2.2, 0.9, 0.75), self.road_half_width - 1.1, Material::Car, 0.0)
                } else if kind < 0.7 {
                    (Vector3::new(0.12, 0.12, 2.5), self.road_half_width + 0.5, Material::Pole, 0.0)
                } else {
                    (Vector3::new(0.2, 0.2, 1.5), self.road_half_width + self.sidewalk_width - 0.6, Material::Pole, 0.0)
                };
                let b = SceneBox {
                    centre: Point3::new(s.x + side * nx * lateral, s.y + side * ny * lateral, z),
                    half,
                    yaw: s.yaw,
                    material,
                    tint: rng.unit() as f32,
                };
                let clearance =
                    if material == Material::Car { self.road_half_width - 2.1 } else { self.road_half_width };
                if self.footprint_clear(&b, clearance) && !self.overlaps(&b) {
                    self.boxes.push(b);
                    if kind >= 0.7 {
                        // A tree: crown above the trunk.
                        let crown = SceneBox {
                            centre: Point3::new(b.centre.x, b.centre.y, 2.6),
                            half: Vector3::new(1.4, 1.4, 1.2),
                            yaw: s.yaw + rng.unit(),
                            material: Material::Foliage,
                            tint: rng.unit() as f32,
                        };
                        self.boxes.push(crown);
                    }
                }
            }
        }
    }

    /// Brightness (0–255 before exposure) of the ground at a world point.
    pub fn ground_albedo(&self, x: f64, y: f64) -> f32 {
        let seed = self.seed;
        if self.scene == Scene::Hall {
            // Floor tiles (0.5 m, each its own shade, with grout joints) under scuffs and grain.
            let fine = fbm2(x, y, 0.15, 4, seed ^ 1);
            let scuffs = fbm2(x, y, 1.5, 3, seed ^ 2);
            let (u, w) = (x.rem_euclid(0.5), y.rem_euclid(0.5));
            if u < 0.015 || w < 0.015 {
                return 70.0 + 30.0 * fine;
            }
            let tile = hash3((x / 0.5).floor() as i64, (y / 0.5).floor() as i64, 4, seed) * 50.0;
            return 110.0 + tile + 50.0 * fine + 30.0 * scuffs;
        }
        let (d, arc, _) = self.field.at(x, y);
        let fine = fbm2(x, y, 0.6, 5, seed ^ 1);
        if let Some((across, along)) = self.cross_road(x, y, self.road_half_width) {
            if d >= self.road_half_width - 0.5 {
                // Cross-road asphalt with its own dashed centre line; the route's edge line stops.
                let grain = fbm2(x, y, 0.2, 4, seed ^ 5);
                let patches = fbm2(x, y, 2.5, 3, seed ^ 6);
                let dashed = across < 0.08 && along.rem_euclid(9.0) < 4.5 && d > self.road_half_width + 1.0;
                return if dashed { 215.0 + 20.0 * fine } else { 45.0 + 70.0 * grain + 45.0 * patches };
            }
        }
        if d < self.road_half_width {
            // Asphalt (fine grain over larger patches), dashed lane lines, edge lines.
            let grain = fbm2(x, y, 0.2, 4, seed ^ 5);
            let patches = fbm2(x, y, 2.5, 3, seed ^ 6);
            let mut v = 45.0 + 70.0 * grain + 45.0 * patches;
            if (d - self.road_half_width / 2.0).abs() < 0.08 && (arc % 9.0) < 4.5 {
                v = 215.0 + 20.0 * fine;
            }
            if (d - (self.road_half_width - 0.35)).abs() < 0.08 {
                v = 205.0 + 20.0 * fine;
            }
            v
        } else if d < self.road_half_width + 0.25 {
            170.0 + 40.0 * fine // kerb
        } else if d < self.road_half_width + self.sidewalk_width {
            // Paving slabs with joints.
            let (u, w) = (x.rem_euclid(0.6), y.rem_euclid(0.6));
            let joint = u < 0.03 || w < 0.03;
            let slab = hash3((x / 0.6).floor() as i64, (y / 0.6).floor() as i64, 3, seed) * 30.0;
            if joint {
                90.0 + 20.0 * fine
            } else {
                130.0 + slab + 40.0 * fine
            }
        } else {
            55.0 + 90.0 * fbm2(x, y, 3.0, 6, seed ^ 2) // verge
        }
    }

    /// Brightness of a box surface at local face coordinates `(u, v)` (metres) on face `face`.
    pub fn box_albedo(&self, b: &SceneBox, face: usize, u: f64, v: f64) -> f32 {
        let seed = self.seed ^ ((b.tint * 1e6) as u64);
        let fine = fbm2(u, v + face as f64 * 100.0, 0.8, 5, seed);
        match b.material {
            Material::Facade => {
                let base = 90.0 + 110.0 * b.tint;
                if face >= 4 {
                    return base * 0.7 + 40.0 * fine; // roof / underside
                }
                let (cu, cv) = (u.rem_euclid(3.0), v.rem_euclid(3.2));
                let window = cu > 0.8 && cu < 2.2 && cv > 1.0 && cv < 2.6 && v > 1.0;
                if window {
                    35.0 + 50.0 * hash3((u / 3.0).floor() as i64, (v / 3.2).floor() as i64, face as i64, seed)
                        + 20.0 * fine
                } else {
                    base + 45.0 * fine - 20.0
                }
            }
            Material::Car => {
                let body = 60.0 + 170.0 * b.tint;
                if v > 0.9 && face < 4 {
                    40.0 + 30.0 * fine // windows
                } else {
                    body + 25.0 * fine
                }
            }
            Material::Pole => 110.0 + 60.0 * fine,
            // A bright board with a dark rim and a dark symbol bar across it.
            Material::Sign => {
                let (du, dv) = (u.rem_euclid(0.9) - 0.45, v.rem_euclid(0.9) - 0.45);
                if du.abs() > 0.38 || dv.abs() > 0.38 {
                    35.0 + 20.0 * fine
                } else if dv.abs() < 0.09 {
                    60.0 + 20.0 * fine
                } else {
                    225.0 + 20.0 * fine
                }
            }
            Material::Foliage => 30.0 + 110.0 * fbm2(u * 3.0, v * 3.0, 0.5, 4, seed),
            // Concrete blocks (0.4 x 0.2 m, each its own shade, stretcher bond) with mortar joints.
            Material::Wall => {
                let row = (v / 0.2).floor();
                let shifted = u + if row.rem_euclid(2.0) == 0.0 { 0.0 } else { 0.2 };
                let (bu, bv) = (shifted.rem_euclid(0.4), v.rem_euclid(0.2));
                if bu < 0.012 || bv < 0.012 {
                    return 60.0 + 25.0 * fine;
                }
                let block = hash3((shifted / 0.4).floor() as i64, row as i64, face as i64, seed) * 60.0;
                80.0 + 80.0 * b.tint + block + 40.0 * fbm2(u, v, 0.1, 4, seed ^ 3)
            }
            // Planks with dark gaps.
            Material::Crate => {
                let plank = v.rem_euclid(0.15) < 0.015 || u.rem_euclid(0.6) < 0.02;
                let wood = 90.0 + 100.0 * b.tint + 50.0 * fbm2(u * 4.0, v * 0.5, 0.4, 4, seed);
                if plank {
                    35.0 + 20.0 * fine
                } else {
                    wood
                }
            }
            Material::Ground => self.ground_albedo(u, v),
        }
    }
}

/// Cross roads every 120–220 m of the route (not in its first 40 m).
fn crossings_along(route: &Route, seed: u64) -> Vec<Crossing> {
    let mut rng = SplitMix64::new(seed ^ 0x7869_6e67);
    let states = route.states();
    let (mut out, mut arc) = (Vec::new(), 0.0);
    let mut next = 40.0 + 100.0 * rng.unit();
    for w in states.windows(2) {
        arc += (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
        if arc >= next {
            out.push(Crossing { x: w[1].x, y: w[1].y, yaw: w[1].yaw });
            next = arc + 120.0 + 100.0 * rng.unit();
        }
    }
    out
}
