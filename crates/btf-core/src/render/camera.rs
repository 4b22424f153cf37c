//! The perspective camera: the one definition of pixel rays and of the view-projection matrix
//! the G-buffer pass rasterises with.
//!
//! World space is right-handed with +y up. Pixel (x, y) (rows top to bottom, like
//! [`crate::image::Image`]) is centred at NDC ((x + 0.5) / w * 2 - 1, 1 - (y + 0.5) / h * 2),
//! which is where a rasteriser samples it; depth maps to [0, 1] (WebGPU / Vulkan clip space,
//! `glam::Mat4::perspective_rh`).

use glam::{Mat4, Vec2, Vec3};

use crate::error::{Error, Result};

/// Near clip plane distance as a fraction of the eye-target distance.
const NEAR_FRACTION: f32 = 1e-3;
/// Far clip plane distance as a multiple of the eye-target distance.
const FAR_FACTOR: f32 = 1e3;
/// [`Camera::orbit`] clamps the elevation to +-this (degrees): at +-90 the up vector is parallel
/// to the view direction and the frame is undefined.
pub const MAX_ORBIT_ELEVATION_DEG: f32 = 89.5;

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Where the camera is (world).
    pub eye: Vec3,
    /// The point it looks at.
    pub target: Vec3,
    /// The world direction that is up in the image (need not be orthogonal to the view).
    pub up: Vec3,
    /// Vertical field of view in radians, in (0, pi).
    pub fov_y: f32,
}

impl Camera {
    /// A camera on a sphere of radius `distance` around `target`: `azimuth_deg` turns about +y
    /// from +z (0 = on the +z axis looking towards -z, 90 = on +x), `elevation_deg` lifts from the
    /// horizontal plane towards +y (clamped to +-[`MAX_ORBIT_ELEVATION_DEG`]); up is +y.
    /// Validity (finite values, positive distance, field of view in (0, 180) degrees) is
    /// checked by [`Camera::validate`], which every renderer calls.
    pub fn orbit(target: Vec3, distance: f32, azimuth_deg: f32, elevation_deg: f32, fov_y_deg: f32) -> Camera {
        let el = elevation_deg.clamp(-MAX_ORBIT_ELEVATION_DEG, MAX_ORBIT_ELEVATION_DEG).to_radians();
        let az = azimuth_deg.to_radians();
        let dir = Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
        Camera { eye: target + distance * dir, target, up: Vec3::Y, fov_y: fov_y_deg.to_radians() }
    }

    /// Errors when a value is not finite, eye and target coincide, up is parallel to the view
    /// or the field of view is outside (0, pi).
    pub fn validate(&self) -> Result<()> {
        let bad = |why: &str| Err(Error::InvalidArgument(format!("camera {self:?}: {why}")));
        if !(self.eye.is_finite() && self.target.is_finite() && self.up.is_finite() && self.fov_y.is_finite()) {
            return bad("a value is not finite");
        }
        if !(self.fov_y > 0.0 && self.fov_y < std::f32::consts::PI) {
            return bad("the vertical field of view must lie in (0, 180) degrees");
        }
        let forward = self.target - self.eye;
        if forward.length() < 1e-6 {
            return bad("eye and target coincide");
        }
        if forward.normalize().cross(self.up.normalize_or_zero()).length() < 1e-6 {
            return bad("up is parallel to the viewing direction");
        }
        Ok(())
    }

    /// Distance from the eye to the target.
    pub fn distance(&self) -> f32 {
        (self.target - self.eye).length()
    }

    /// The world-to-camera matrix (right-handed, looking down -z).
    pub fn view_matrix(&self) -> Mat4 {
        Mat4::look_at_rh(self.eye, self.target, self.up)
    }

    /// The projection for an image of `aspect` = width / height (depth in [0, 1]).
    pub fn projection(&self, aspect: f32) -> Mat4 {
        let (near, far) = self.depth_range();
        Mat4::perspective_rh(self.fov_y, aspect, near, far)
    }

    /// The near and far clipping distances along the viewing direction (world units): what the
    /// rasteriser keeps, and so what the CPU ray cast keeps.
    pub fn depth_range(&self) -> (f32, f32) {
        let d = self.distance();
        (NEAR_FRACTION * d, FAR_FACTOR * d)
    }

    /// Projection times view for an image of `width` x `height` pixels: what the G-buffer
    /// pass's vertex shader multiplies world positions by.
    pub fn view_projection(&self, width: u32, height: u32) -> Mat4 {
        self.projection(width as f32 / height as f32) * self.view_matrix()
    }

    /// The unit world direction of the ray through image point `pixel` (in pixels, (0, 0) the
    /// top-left corner of the image, (x + 0.5, y + 0.5) the centre of pixel (x, y)).
    pub fn ray_direction(&self, pixel: Vec2, width: u32, height: u32) -> Vec3 {
        let forward = (self.target - self.eye).normalize();
        let right = forward.cross(self.up).normalize();
        let up = right.cross(forward);
        let ndc = Vec2::new(pixel.x / width as f32 * 2.0 - 1.0, 1.0 - pixel.y / height as f32 * 2.0);
        let tan_half = (0.5 * self.fov_y).tan();
        let aspect = width as f32 / height as f32;
        (forward + right * (ndc.x * tan_half * aspect) + up * (ndc.y * tan_half)).normalize()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec4Swizzles;

    /// Float rounding of a 4x4 transform and a normalisation, in NDC units.
    const NDC_TOLERANCE: f32 = 1e-5;

    #[test]
    fn orbit_places_the_eye_where_the_angles_say() {
        let c = Camera::orbit(Vec3::new(1.0, 2.0, 3.0), 2.0, 90.0, 0.0, 45.0);
        assert!((c.eye - Vec3::new(3.0, 2.0, 3.0)).length() < 1e-5, "{:?}", c.eye);
        let top = Camera::orbit(Vec3::ZERO, 1.0, 0.0, 120.0, 45.0);
        assert!((top.eye.y - MAX_ORBIT_ELEVATION_DEG.to_radians().sin()).abs() < 1e-6);
        top.validate().unwrap();
        assert!(Camera::orbit(Vec3::ZERO, 0.0, 0.0, 10.0, 45.0).validate().is_err());
        assert!(Camera::orbit(Vec3::ZERO, 1.0, 0.0, 10.0, 180.0).validate().is_err());
        assert!(Camera::orbit(Vec3::ZERO, f32::NAN, 0.0, 10.0, 40.0).validate().is_err());
    }

    #[test]
    fn rays_project_back_to_their_pixels() {
        let c = Camera::orbit(Vec3::ZERO, 3.0, 30.0, 40.0, 50.0);
        let (w, h) = (64, 48);
        let vp = c.view_projection(w, h);
        for (px, py) in [(0.5, 0.5), (63.5, 47.5), (10.25, 30.75), (32.0, 24.0)] {
            let d = c.ray_direction(Vec2::new(px, py), w, h);
            let p = c.eye + 2.7 * d;
            let clip = vp * p.extend(1.0);
            let ndc = clip.xy() / clip.w;
            let expected = Vec2::new(px / w as f32 * 2.0 - 1.0, 1.0 - py / h as f32 * 2.0);
            assert!((ndc - expected).abs().max_element() < NDC_TOLERANCE, "pixel ({px}, {py}): {ndc} vs {expected}");
            let depth = clip.z / clip.w;
            assert!((0.0..=1.0).contains(&depth), "depth {depth}");
        }
        // The centre ray looks at the target.
        let d = c.ray_direction(Vec2::new(32.0, 24.0), w, h);
        assert!((d - (c.target - c.eye).normalize()).length() < 1e-6);
    }
}
