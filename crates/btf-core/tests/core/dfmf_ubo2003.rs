//! UBO2003 / ATRIUM archives: our fixture writer against our reader (JPEG and HDR, stored and
//! deflated, ATRIUM orientation), bad archives, and every truncation plus seeded byte flips of a
//! small archive (errors, never panics).

use btf_core::formats::ubo2003::{
    FixtureImage, JpegTransfer, Ubo2003Archive, Ubo2003Options, parse_angles, write_ubo2003_zip, zip_bytes,
};
use btf_core::{BtfMeta, BtfSamples, DirectionSet, Precision, SampleSource};
use glam::Vec3;

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("btf-ubo2003");
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn deg(list: &[[f32; 2]]) -> DirectionSet {
    DirectionSet::from_angles("deg", list.iter().map(|a| [a[0].to_radians(), a[1].to_radians()]).collect()).unwrap()
}

/// Smooth images (JPEG-friendly) that differ per (view, light) and from top to bottom.
fn source(w: u32, h: u32) -> BtfSamples {
    let views = deg(&[[0.0, 0.0], [30.0, 90.0]]);
    let lights = deg(&[[0.0, 0.0], [45.0, 180.0], [60.0, 300.0]]);
    let mut b = BtfSamples::zeros(views, lights, w, h, Precision::F32, BtfMeta::new("zip")).unwrap();
    for v in 0..2 {
        for l in 0..3 {
            for y in 0..h {
                for x in 0..w {
                    let t = (x as f32 / w as f32, y as f32 / h as f32);
                    let base = 0.15 + 0.1 * (v * 3 + l) as f32;
                    b.set(v, l, x, y, Vec3::new(base + 0.3 * t.1, base + 0.2 * t.0, 0.6 - 0.3 * t.1));
                }
            }
        }
    }
    b
}

/// JPEG at quality 100 of smooth images: the DCT quantisation and 4:2:2 chroma subsampling of
/// the encoder leave a few codes of error (measured: at most 3 here); 6 of 255 bounds it.
const JPEG_CODE_TOLERANCE: i32 = 6;

#[test]
fn jpeg_archives_round_trip() {
    let src = source(16, 8);
    for deflate in [false, true] {
        let path = tmp(&format!("jpeg-{deflate}.zip"));
        let image = FixtureImage::Jpeg { quality: 100, transfer: JpegTransfer::Srgb };
        write_ubo2003_zip(&src, &path, image, deflate).unwrap();
        let a = Ubo2003Archive::open(&path).unwrap();
        assert_eq!((a.width(), a.height(), a.views().len(), a.lights().len()), (16, 8, 2, 3));
        for (got, want) in a.views().angles().iter().zip(src.views().angles()) {
            assert!((got[0] - want[0]).abs() < 1e-6 && (got[1] - want[1]).abs() < 1e-6);
        }
        let mut worst = 0;
        for v in 0..2 {
            for l in 0..3 {
                for y in 0..8 {
                    for x in 0..16 {
                        let code = a.code(v, l, x, y).unwrap();
                        let want = src.sample(v, l, x, y).to_array().map(|c| JpegTransfer::Srgb.encode(c));
                        for c in 0..3 {
                            worst = worst.max((code[c] as i32 - want[c] as i32).abs());
                        }
                        let lin = a.sample(v, l, x, y);
                        assert!((lin.x - JpegTransfer::Srgb.decode(code[0])).abs() < 1e-7);
                    }
                }
            }
        }
        println!("JPEG deflate={deflate}: worst code error {worst}");
        assert!(worst <= JPEG_CODE_TOLERANCE, "worst code error {worst} > {JPEG_CODE_TOLERANCE}");
        assert!(a.info().summary().contains("UBO2003"));
        assert_eq!(&Ubo2003Archive::inspect(&path).unwrap(), a.info());
    }
    // Linear transfer: sample = code / 255.
    let path = tmp("jpeg-linear.zip");
    write_ubo2003_zip(&src, &path, FixtureImage::Jpeg { quality: 95, transfer: JpegTransfer::Linear }, false).unwrap();
    let opts = Ubo2003Options { jpeg_transfer: JpegTransfer::Linear, ..Default::default() };
    let a = Ubo2003Archive::open_with(&path, opts).unwrap();
    assert_eq!(a.sample(1, 2, 3, 4).x, a.code(1, 2, 3, 4).unwrap()[0] as f32 / 255.0);
}

/// RGBE keeps 8 mantissa bits of the largest channel (relative error <= 2^-8 of it), f16 adds
/// 2^-11: 5e-3 of values below 1 bounds both.
const HDR_TOLERANCE: f32 = 5e-3;

#[test]
fn hdr_archives_round_trip_in_both_orientations() {
    let src = source(5, 7);
    for atrium in [false, true] {
        let path = tmp(&format!("hdr-{atrium}.zip"));
        write_ubo2003_zip(&src, &path, FixtureImage::Hdr { atrium }, true).unwrap();
        let a = Ubo2003Archive::open(&path).unwrap();
        assert_eq!((a.width(), a.height()), (5, 7));
        for v in 0..2 {
            for l in 0..3 {
                for y in 0..7 {
                    for x in 0..5 {
                        let d = (a.sample(v, l, x, y) - src.sample(v, l, x, y)).abs().max_element();
                        assert!(d < HDR_TOLERANCE, "atrium {atrium}: ({v},{l},{x},{y}) off by {d}");
                    }
                }
            }
        }
        assert!(a.code(0, 0, 0, 0).is_none());
    }
}

fn entries(names: &[&str]) -> Vec<(String, Vec<u8>)> {
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
        .encode(&[40, 90, 200, 50, 100, 210, 60, 110, 220, 70, 120, 230], 2, 2, image::ExtendedColorType::Rgb8)
        .unwrap();
    names.iter().map(|n| (n.to_string(), jpeg.clone())).collect()
}

fn open_err(zip: Vec<u8>) -> String {
    Ubo2003Archive::from_bytes(&zip, "bad.zip", Ubo2003Options::default()).expect_err("must fail").to_string()
}

#[test]
fn bad_archives_have_clear_errors() {
    let good = ["a/1 tl000 pl000 tv000 pv000.jpg", "a/2 tl030 pl000 tv000 pv000.jpg"];
    assert!(
        Ubo2003Archive::from_bytes(&zip_bytes(&entries(&good), false).unwrap(), "ok.zip", Default::default()).is_ok()
    );
    let with_readme =
        zip_bytes(&[entries(&good), vec![("readme.txt".into(), b"hi".to_vec())]].concat(), false).unwrap();
    let a = Ubo2003Archive::from_bytes(&with_readme, "ok.zip", Default::default()).unwrap();
    assert_eq!(a.info().skipped, ["readme.txt"]);

    let e = open_err(
        zip_bytes(&entries(&["1 tl000 pl000 tv000 pv000.jpg", "2 tl030 pl000 tv010 pv000.jpg"]), false).unwrap(),
    );
    assert!(e.contains("2 of the 4 (view, light) images are missing"), "{e}");
    let e = open_err(
        zip_bytes(&entries(&["1 tl000 pl000 tv000 pv000.jpg", "2 tl000 pl000 tv000 pv000.jpg"]), false).unwrap(),
    );
    assert!(e.contains("two images for light"), "{e}");
    let e = open_err(zip_bytes(&entries(&["1 tl000 pv000.jpg"]), false).unwrap());
    assert!(e.contains("cannot read the angles"), "{e}");
    let e = open_err(
        zip_bytes(&entries(&["1 tl000 pl000 tv000 pv000.jpg", "2 tl030 pl000 tv000 pv000.hdr"]), false).unwrap(),
    );
    assert!(e.contains("mixes JPEG and HDR"), "{e}");
    let e = open_err(zip_bytes(&[("readme.txt".to_string(), b"x".to_vec())], false).unwrap());
    assert!(e.contains("no .jpg or .hdr images"), "{e}");
    let e = open_err(b"!DFMF08FC not a zip".to_vec());
    assert!(e.contains("not a readable ZIP archive"), "{e}");
    let mut broken = entries(&good);
    broken[1].1.truncate(20);
    let e = open_err(zip_bytes(&broken, true).unwrap());
    assert!(e.contains("a/2 tl030"), "{e}");
    let e = open_err(zip_bytes(&entries(&["1 tl000 pl000 tv100 pv000.jpg"]), false).unwrap());
    assert!(e.contains("views directions") && e.contains("theta must lie in"), "{e}");
    // The decoded size is bounded before anything is allocated.
    let opts = Ubo2003Options { max_bytes: 10, ..Default::default() };
    let r = Ubo2003Archive::from_bytes(&zip_bytes(&entries(&good), false).unwrap(), "big.zip", opts);
    assert!(r.is_err_and(|e| e.to_string().contains("over the")));
    assert_eq!(parse_angles("x/00008 tl000 pl000 tv030 pv030.jpg"), Some([0.0, 0.0, 30.0, 30.0]));
}

#[test]
fn mismatched_image_sizes_are_errors() {
    let mut e = entries(&["1 tl000 pl000 tv000 pv000.jpg"]);
    let mut other = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut other, 90)
        .encode(&[128u8; 3 * 3 * 2], 3, 2, image::ExtendedColorType::Rgb8)
        .unwrap();
    e.push(("2 tl030 pl000 tv000 pv000.jpg".into(), other));
    let msg = open_err(zip_bytes(&e, false).unwrap());
    assert!(msg.contains("3 x 2 texels, the first image 2 x 2"), "{msg}");
}

/// An image that declares a huge size is refused from its header, before it is decoded (the
/// reader once decoded it first: 1.15 GB for a 20000 x 20000 JPEG of a few hundred bytes).
#[test]
fn declared_sizes_are_checked_before_decoding() {
    let mut e = entries(&["1 tl000 pl000 tv000 pv000.jpg"]);
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
        .encode(&[128u8; 2 * 2 * 3], 2, 2, image::ExtendedColorType::Rgb8)
        .unwrap();
    let sof = jpeg.windows(2).position(|w| w == [0xFF, 0xC0]).expect("a baseline SOF0 marker");
    jpeg[sof + 5..sof + 7].copy_from_slice(&20000u16.to_be_bytes());
    jpeg[sof + 7..sof + 9].copy_from_slice(&20000u16.to_be_bytes());
    e.push(("2 tl030 pl000 tv000 pv000.jpg".into(), jpeg));
    let msg = open_err(zip_bytes(&e, false).unwrap());
    assert!(msg.contains("20000 x 20000 texels, the first image 2 x 2"), "{msg}");
}

#[test]
fn truncations_and_flips_never_panic() {
    let src = source(4, 3);
    let path = tmp("mut.zip");
    write_ubo2003_zip(&src, &path, FixtureImage::Jpeg { quality: 80, transfer: JpegTransfer::Srgb }, true).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (mut ok, mut err) = (0, 0);
    let mut check = |b: &[u8]| match Ubo2003Archive::from_bytes(b, "m.zip", Ubo2003Options::default()) {
        Ok(a) => {
            ok += 1;
            for v in 0..a.views().len() {
                for l in 0..a.lights().len() {
                    assert!(a.sample(v, l, a.width() - 1, a.height() - 1).is_finite());
                }
            }
        }
        Err(_) => err += 1,
    };
    for len in 0..bytes.len() {
        check(&bytes[..len]);
    }
    let mut s = 7u64;
    for _ in 0..1500 {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut m = bytes.clone();
        let at = (s >> 33) as usize % m.len();
        m[at] ^= 1 << ((s >> 20) % 8);
        check(&m);
    }
    println!("ubo2003 mutations: {} truncations + 1500 flips, {ok} read, {err} rejected", bytes.len());
}
