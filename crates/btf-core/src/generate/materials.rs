//! The continuous fields of each procedural material over the texel plane.
//!
//! A field maps a position p (texels, on the infinite plane) to a [`Surface`]: a normalised
//! height in [0, 1] (scaled to texels by the material's relief), a diffuse albedo, a GGX alpha,
//! a specular F0 and a sheen weight. Every random choice is a hash of integer coordinates and
//! the seed ([`super::noise`]). With a period (tileable mode) every lattice, layout length and
//! offset is snapped so that the field repeats every `period` texels in x and y; without one,
//! nothing repeats (except the designed motifs of the structured materials, which are what
//! makes them structured).

use glam::{Vec2, Vec3};

use super::Material;
use super::noise::{Lattice, derive_seed, hash2, smoothstep, snap_length, unit, unit_k};

/// The material parameters at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Surface {
    /// Height, normalised to [0, 1] of the material's relief.
    pub(crate) height: f32,
    /// Diffuse albedo, linear RGB in [0, 1].
    pub(crate) albedo: Vec3,
    /// GGX (Trowbridge-Reitz) alpha, the square of perceptual roughness.
    pub(crate) alpha: f32,
    /// Specular reflectance at normal incidence (dielectric, achromatic).
    pub(crate) f0: f32,
    /// Weight of the sheen (Charlie) lobe, 0 for non-fibrous materials.
    pub(crate) sheen: f32,
}

/// Seed tags: one independent 32-bit seed per use of the user's 64-bit seed.
mod tag {
    pub(super) const PALETTE: u32 = 1;
    pub(super) const A: u32 = 2;
    pub(super) const B: u32 = 3;
    pub(super) const C: u32 = 4;
    pub(super) const D: u32 = 5;
    pub(super) const E: u32 = 6;
    pub(super) const F: u32 = 7;
    pub(super) const OFFSET: u32 = 8;
}

/// Linear RGB from 8-bit sRGB-ish design values (a plain 2.2 power; these are art constants).
fn rgb(r: u8, g: u8, b: u8) -> Vec3 {
    Vec3::new(r as f32, g as f32, b as f32).map(|c| (c / 255.0).powf(2.2))
}

/// Picks one of `palette` by the seed.
fn pick(palette: &[Vec3], seed: u64) -> Vec3 {
    let i = derive_seed(seed, tag::PALETTE) as usize % palette.len();
    palette[i]
}

/// A seed-dependent layout offset in [0, 1)^2 of `span` texels (a translation keeps a periodic
/// layout periodic).
fn offset(seed: u64, span: Vec2) -> Vec2 {
    let h = derive_seed(seed, tag::OFFSET);
    Vec2::new(unit_k(h, 1), unit_k(h, 2)) * span
}

/// The field of one material for one seed.
#[derive(Clone, Debug)]
pub(crate) struct Field {
    kind: Kind,
    /// Tileable period in texels (node coordinates wrap), or none.
    period: Option<u32>,
}

#[derive(Clone, Debug)]
enum Kind {
    Leather(Leather),
    Carpet(Carpet),
    Fabric(Fabric),
    Wood(Wood),
    Stone(Stone),
    Wallpaper(Wallpaper),
    Bricks(Bricks),
}

impl Field {
    /// The field of `material` for `seed`, periodic with `period` texels if given.
    pub(crate) fn new(material: Material, seed: u64, period: Option<u32>) -> Self {
        let kind = match material {
            Material::Leather => Kind::Leather(Leather::new(seed, period)),
            Material::Carpet => Kind::Carpet(Carpet::new(seed, period)),
            Material::Fabric => Kind::Fabric(Fabric::new(seed, period)),
            Material::Wood => Kind::Wood(Wood::new(seed, period)),
            Material::Stone => Kind::Stone(Stone::new(seed, period)),
            Material::Wallpaper => Kind::Wallpaper(Wallpaper::new(seed, period)),
            Material::Bricks => Kind::Bricks(Bricks::new(seed, period)),
        };
        Self { kind, period }
    }

    /// The surface at continuous position `p` (texels).
    pub(crate) fn at(&self, p: Vec2) -> Surface {
        let s = match &self.kind {
            Kind::Leather(m) => m.at(p),
            Kind::Carpet(m) => m.at(p),
            Kind::Fabric(m) => m.at(p),
            Kind::Wood(m) => m.at(p),
            Kind::Stone(m) => m.at(p),
            Kind::Wallpaper(m) => m.at(p),
            Kind::Bricks(m) => m.at(p),
        };
        Surface {
            height: if s.height.is_finite() { s.height.clamp(0.0, 1.0) } else { 0.0 },
            albedo: s.albedo.clamp(Vec3::ZERO, Vec3::ONE),
            alpha: s.alpha.clamp(super::shading::MIN_ALPHA, 1.0),
            f0: s.f0.clamp(0.0, 1.0),
            sheen: s.sheen.max(0.0),
        }
    }

    /// The surface at grid node (i, j), i.e. at the texel centre (i + 0.5, j + 0.5). In tileable
    /// mode the node indices wrap first, so the nodes repeat bit for bit.
    pub(crate) fn node(&self, i: i32, j: i32) -> Surface {
        let (i, j) = match self.period {
            Some(n) => (i.rem_euclid(n as i32), j.rem_euclid(n as i32)),
            None => (i, j),
        };
        self.at(Vec2::new(i as f32 + 0.5, j as f32 + 0.5))
    }

    /// The period of the designed layout, texels, for structured materials.
    pub(crate) fn layout_period(&self) -> Option<Vec2> {
        match &self.kind {
            Kind::Fabric(m) => Some(m.pitch * 2.0),
            Kind::Wallpaper(m) => Some(m.motif),
            Kind::Bricks(m) => Some(Vec2::new(m.len, m.course * 2.0)),
            _ => None,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Leather: grain cells (warped Worley) bulging between creases; dark, moderately glossy.

#[derive(Clone, Debug)]
struct Leather {
    cells: Lattice,
    warp_x: Lattice,
    warp_y: Lattice,
    pores: Lattice,
    tone: Lattice,
    colour: Vec3,
}

impl Leather {
    fn new(seed: u64, period: Option<u32>) -> Self {
        let palette = [rgb(92, 62, 44), rgb(60, 42, 34), rgb(40, 36, 34), rgb(110, 58, 36)];
        Self {
            cells: Lattice::square(6.5, period, derive_seed(seed, tag::A)),
            warp_x: Lattice::square(18.0, period, derive_seed(seed, tag::B)),
            warp_y: Lattice::square(18.0, period, derive_seed(seed, tag::C)),
            pores: Lattice::square(1.4, period, derive_seed(seed, tag::D)),
            tone: Lattice::square(40.0, period, derive_seed(seed, tag::E)),
            colour: pick(&palette, seed),
        }
    }

    fn at(&self, p: Vec2) -> Surface {
        let w = Vec2::new(self.warp_x.fbm(p, 2, 0.5), self.warp_y.fbm(p, 2, 0.5)) * 2.5;
        let c = self.cells.worley(p + w, 0.9);
        // F2 - F1 grows from 0 on a cell border: the crease between two grain cells.
        let grain = smoothstep(0.0, 2.4, c.f2 - c.f1);
        let bulge = 0.78 + 0.22 * unit(c.id);
        let pores = 0.5 + 0.5 * self.pores.value(p);
        let tone = 0.85 + 0.3 * (0.5 + 0.5 * self.tone.fbm(p, 3, 0.5));
        Surface {
            height: 0.05 + 0.8 * grain * bulge + 0.12 * pores,
            albedo: self.colour * tone * (0.55 + 0.45 * grain) * (0.9 + 0.1 * pores),
            alpha: 0.5 + (0.28 - 0.5) * grain,
            f0: 0.04,
            sheen: 0.0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Carpet: tall rounded fibre tufts on a jittered lattice with deep gaps; rough, a little sheen.

#[derive(Clone, Debug)]
struct Carpet {
    tufts: Lattice,
    cell: f32,
    fibres: Lattice,
    tone: Lattice,
    colour: Vec3,
}

impl Carpet {
    fn new(seed: u64, period: Option<u32>) -> Self {
        let palette = [rgb(150, 40, 44), rgb(48, 70, 130), rgb(70, 110, 60), rgb(170, 150, 120), rgb(110, 110, 115)];
        let cell = snap_length(4.5, period);
        Self {
            tufts: Lattice::square(cell, period, derive_seed(seed, tag::A)),
            cell,
            fibres: Lattice::square(0.9, period, derive_seed(seed, tag::B)),
            tone: Lattice::square(30.0, period, derive_seed(seed, tag::C)),
            colour: pick(&palette, seed),
        }
    }

    fn at(&self, p: Vec2) -> Surface {
        let (mut best, mut best_id) = (0.0f32, 0u32);
        for (c, id) in self.tufts.features(p, 0.7) {
            let r = self.cell * (0.55 + 0.2 * unit_k(id, 3));
            let d2 = p.distance_squared(c) / (r * r);
            if d2 < 1.0 {
                let top = 0.72 + 0.28 * unit_k(id, 4);
                let dome = top * (1.0 - d2).sqrt().powf(0.6);
                if dome > best {
                    best = dome;
                    best_id = id;
                }
            }
        }
        let fibre = self.fibres.gradient(p);
        let tuft_tone = 0.8 + 0.4 * unit_k(best_id, 5);
        let tone = 0.9 + 0.2 * (0.5 + 0.5 * self.tone.fbm(p, 2, 0.5));
        let backing = self.colour * 0.45;
        let pile = self.colour * tuft_tone * (0.92 + 0.08 * fibre);
        Surface {
            height: best * (0.93 + 0.07 * fibre),
            albedo: backing.lerp(pile, smoothstep(0.0, 0.2, best)) * tone,
            alpha: 0.85,
            f0: 0.03,
            sheen: 0.35,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Fabric: a plain weave of warp (along y) and weft (along x) threads passing over and under;
// two-tone, with sheen.

#[derive(Clone, Debug)]
struct Fabric {
    /// Thread pitch (texels) along x (warp spacing) and y (weft spacing).
    pitch: Vec2,
    slub_warp: Lattice,
    slub_weft: Lattice,
    fuzz: Lattice,
    warp: Vec3,
    weft: Vec3,
    shift: Vec2,
}

impl Fabric {
    fn new(seed: u64, period: Option<u32>) -> Self {
        let warps = [rgb(200, 190, 170), rgb(60, 70, 110), rgb(120, 30, 40), rgb(70, 90, 70)];
        let wefts = [rgb(150, 140, 120), rgb(170, 150, 90), rgb(75, 75, 85), rgb(180, 170, 160)];
        let h = derive_seed(seed, tag::F) as usize;
        // The over/under pattern repeats every two threads: snap the pitch so that two pitches
        // divide the period.
        let p2 = snap_length(8.0, period) / 2.0;
        let pitch = Vec2::splat(p2);
        Self {
            pitch,
            slub_warp: Lattice::new(Vec2::new(4.0, 9.0), period, derive_seed(seed, tag::A)),
            slub_weft: Lattice::new(Vec2::new(9.0, 4.0), period, derive_seed(seed, tag::B)),
            fuzz: Lattice::square(0.8, period, derive_seed(seed, tag::C)),
            warp: pick(&warps, seed),
            weft: wefts[h % wefts.len()],
            shift: offset(seed, pitch * 2.0),
        }
    }

    fn at(&self, p: Vec2) -> Surface {
        let g = (p + self.shift) / self.pitch;
        let cell = g.floor();
        let f = g - cell - 0.5;
        let sx = if (cell.x as i64).rem_euclid(2) == 0 { 1.0 } else { -1.0 };
        let sy = if (cell.y as i64).rem_euclid(2) == 0 { 1.0 } else { -1.0 };
        let pi = std::f32::consts::PI;
        // Thread centre heights: the warp of column ix lies on top at crossings with ix + iy
        // even, the weft on top where it is odd.
        let warp_z = 0.5 + 0.28 * sx * (pi * (g.y - 0.5)).cos();
        let weft_z = 0.5 - 0.28 * sy * (pi * (g.x - 0.5)).cos();
        let prof = |t: f32| (1.0 - (t / 0.46) * (t / 0.46)).max(0.0).sqrt();
        let warp_h = warp_z + 0.3 * (2.0 * prof(f.x) - 1.0);
        let weft_h = weft_z + 0.3 * (2.0 * prof(f.y) - 1.0);
        let top = smoothstep(-0.06, 0.06, warp_h - weft_h);
        let fuzz = self.fuzz.value(p);
        let h = warp_h.max(weft_h);
        let warp = self.warp * (0.85 + 0.15 * self.slub_warp.value(p));
        let weft = self.weft * (0.85 + 0.15 * self.slub_weft.value(p));
        Surface {
            height: (h - 0.2) / 0.9 + 0.03 * fuzz,
            albedo: weft.lerp(warp, top) * (0.95 + 0.05 * fuzz),
            alpha: 0.6,
            f0: 0.04,
            sheen: 0.8,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Wood: warped growth-ring stripes along x, elongated pores; low relief, varnished.

#[derive(Clone, Debug)]
struct Wood {
    /// Distance between growth rings (texels, along y).
    spacing: f32,
    warp: Lattice,
    streaks: Lattice,
    pores: Lattice,
    early: Vec3,
    late: Vec3,
}

impl Wood {
    fn new(seed: u64, period: Option<u32>) -> Self {
        let early = [rgb(200, 150, 100), rgb(150, 100, 62), rgb(190, 120, 80), rgb(215, 185, 140)];
        let i = derive_seed(seed, tag::PALETTE) as usize % early.len();
        Self {
            spacing: snap_length(7.0, period),
            warp: Lattice::new(Vec2::new(60.0, 16.0), period, derive_seed(seed, tag::A)),
            streaks: Lattice::new(Vec2::new(14.0, 0.9), period, derive_seed(seed, tag::B)),
            pores: Lattice::new(Vec2::new(3.5, 0.8), period, derive_seed(seed, tag::C)),
            early: early[i],
            late: early[i] * Vec3::new(0.55, 0.48, 0.42),
        }
    }

    fn at(&self, p: Vec2) -> Surface {
        let t = p.y / self.spacing + 1.4 * self.warp.fbm(p, 3, 0.5);
        let ring = t - t.floor();
        let late = smoothstep(0.55, 0.85, ring) * (1.0 - smoothstep(0.9, 1.0, ring));
        let pore = smoothstep(0.72, 0.9, 0.5 + 0.5 * self.pores.value(p));
        let streak = self.streaks.value(p);
        Surface {
            height: 0.8 - 0.3 * late - 0.45 * pore + 0.05 * streak,
            albedo: self.early.lerp(self.late, late) * (0.9 + 0.1 * streak) * (1.0 - 0.35 * pore),
            alpha: 0.09 + 0.3 * pore,
            f0: 0.05,
            sheen: 0.0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Stone: rough fBm relief with grey speckles (grains of darker and lighter minerals).

#[derive(Clone, Debug)]
struct Stone {
    relief: Lattice,
    detail: Lattice,
    grains: Lattice,
    tone: Lattice,
    matrix: Vec3,
}

impl Stone {
    fn new(seed: u64, period: Option<u32>) -> Self {
        let palette = [rgb(140, 138, 132), rgb(120, 115, 110), rgb(160, 150, 135), rgb(105, 108, 112)];
        Self {
            relief: Lattice::square(16.0, period, derive_seed(seed, tag::A)),
            detail: Lattice::square(2.5, period, derive_seed(seed, tag::B)),
            grains: Lattice::square(2.2, period, derive_seed(seed, tag::C)),
            tone: Lattice::square(14.0, period, derive_seed(seed, tag::D)),
            matrix: pick(&palette, seed),
        }
    }

    fn at(&self, p: Vec2) -> Surface {
        let base = self.relief.fbm(p, 6, 0.62);
        let detail = self.detail.gradient(p);
        let grain = self.grains.worley(p, 1.0);
        let kind = unit(grain.id);
        let tone = 0.8 + 0.4 * (0.5 + 0.5 * self.tone.fbm(p, 2, 0.5));
        let (albedo, alpha, f0) = if kind < 0.16 {
            (rgb(30, 30, 32), 0.55, 0.04)
        } else if kind > 0.86 {
            (rgb(210, 208, 200), 0.3, 0.06)
        } else {
            (self.matrix * tone, 0.7, 0.04)
        };
        Surface { height: 0.5 + 1.1 * base + 0.06 * detail, albedo, alpha, f0, sheen: 0.0 }
    }
}

// ---------------------------------------------------------------------------------------------
// Wallpaper: a printed motif (six-petal flowers in a diamond trellis) on paper, embossed.

#[derive(Clone, Debug)]
struct Wallpaper {
    /// Motif period, texels.
    motif: Vec2,
    paper: Lattice,
    paper_low: Lattice,
    ink: Vec3,
    ground: Vec3,
    shift: Vec2,
}

impl Wallpaper {
    fn new(seed: u64, period: Option<u32>) -> Self {
        let inks = [rgb(140, 40, 50), rgb(40, 80, 120), rgb(170, 140, 60), rgb(60, 100, 70)];
        let grounds = [rgb(235, 225, 200), rgb(215, 215, 210), rgb(225, 205, 190)];
        let h = derive_seed(seed, tag::F) as usize;
        let motif = Vec2::splat(snap_length(16.0, period));
        Self {
            motif,
            paper: Lattice::square(1.2, period, derive_seed(seed, tag::A)),
            paper_low: Lattice::square(12.0, period, derive_seed(seed, tag::B)),
            ink: pick(&inks, seed),
            ground: grounds[h % grounds.len()],
            shift: offset(seed, motif),
        }
    }

    fn at(&self, p: Vec2) -> Surface {
        let q = (p + self.shift) / self.motif;
        let l = q - q.floor() - 0.5;
        let r = l.length();
        let petals = 0.3 * (0.65 + 0.35 * (6.0 * l.y.atan2(l.x)).cos());
        // Anti-aliasing width of the print: about 0.7 texel in motif units.
        let aa = 0.7 / self.motif.x;
        let flower = smoothstep(aa, -aa, r - petals).max(smoothstep(0.07 + aa, 0.07 - aa, r));
        let trellis = smoothstep(0.03 + aa, 0.03 - aa, (l.x.abs() + l.y.abs() - 0.47).abs());
        let ink = flower.max(trellis) * (1.0 - smoothstep(0.05, 0.03, r) * 0.6);
        let emboss = smoothstep(-0.08, 0.05, petals + 0.04 - r);
        let paper = 0.5 + 0.5 * self.paper.value(p);
        let low = 0.5 + 0.5 * self.paper_low.value(p);
        Surface {
            height: 0.12 + 0.58 * emboss + 0.2 * paper + 0.1 * low,
            albedo: (self.ground * (0.93 + 0.07 * paper)).lerp(self.ink, ink),
            alpha: 0.55 + (0.22 - 0.55) * ink,
            f0: 0.04 + 0.03 * ink,
            sheen: 0.0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Bricks: running bond with recessed mortar grooves and bevelled, individually tinted bricks.

#[derive(Clone, Debug)]
struct Bricks {
    /// Brick length including one mortar joint, texels.
    len: f32,
    /// Course height including one mortar joint, texels.
    course: f32,
    /// Mortar joint width, texels.
    mortar: f32,
    /// Bricks per period along x and courses per period along y (0 = not periodic).
    wrap: [i32; 2],
    shift: Vec2,
    seed: u32,
    rough: Lattice,
    chips: Lattice,
    speckle: Lattice,
    colour: Vec3,
}

impl Bricks {
    fn new(seed: u64, period: Option<u32>) -> Self {
        let palette = [rgb(150, 70, 50), rgb(170, 100, 60), rgb(120, 60, 50), rgb(190, 160, 110)];
        let len = snap_length(24.0, period);
        let course = snap_length(20.0, period) / 2.0;
        let wrap = match period {
            Some(n) => [(n as f32 / len).round() as i32, (n as f32 / course).round() as i32],
            None => [0, 0],
        };
        Self {
            len,
            course,
            mortar: 1.6,
            wrap,
            shift: offset(seed, Vec2::new(len, course * 2.0)),
            seed: derive_seed(seed, tag::A),
            rough: Lattice::square(2.0, period, derive_seed(seed, tag::B)),
            chips: Lattice::square(5.0, period, derive_seed(seed, tag::C)),
            speckle: Lattice::square(1.1, period, derive_seed(seed, tag::D)),
            colour: pick(&palette, seed),
        }
    }

    fn at(&self, p: Vec2) -> Surface {
        let q = p + self.shift;
        let row = (q.y / self.course).floor();
        let odd = (row as i64).rem_euclid(2) == 1;
        let x = q.x + if odd { 0.5 * self.len } else { 0.0 };
        let col = (x / self.len).floor();
        let lx = x - col * self.len;
        let ly = q.y - row * self.course;
        // Signed distance into the brick face (texels); negative in the mortar.
        let e = lx.min(self.len - lx).min(ly.min(self.course - ly)) - 0.5 * self.mortar;
        let (mut ci, mut ri) = (col as i32, row as i32);
        if self.wrap[0] > 0 {
            ci = ci.rem_euclid(self.wrap[0]);
        }
        if self.wrap[1] > 0 {
            ri = ri.rem_euclid(self.wrap[1]);
        }
        let id = hash2(ci, ri, self.seed);
        let bevel = smoothstep(-0.3, 1.4, e);
        let face = 0.8 + 0.12 * unit_k(id, 1) + 0.08 * self.chips.fbm(p, 2, 0.5);
        let mortar_h = 0.12 + 0.06 * self.rough.value(p);
        let speckle = self.speckle.value(p);
        let tint = Vec3::new(1.0 + 0.1 * (unit_k(id, 3) - 0.5), 1.0, 1.0 - 0.1 * (unit_k(id, 3) - 0.5));
        let brick = self.colour * tint * (0.7 + 0.5 * unit_k(id, 2)) * (0.92 + 0.08 * speckle);
        let mortar = rgb(175, 170, 160) * (0.92 + 0.08 * speckle);
        let in_brick = smoothstep(-0.35, 0.35, e);
        Surface {
            height: mortar_h + (face - mortar_h) * bevel,
            albedo: mortar.lerp(brick, in_brick),
            alpha: 0.9 + (0.65 - 0.9) * in_brick,
            f0: 0.04,
            sheen: 0.0,
        }
    }
}
