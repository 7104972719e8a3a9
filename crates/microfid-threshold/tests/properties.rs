//! Semantics on hand-checked images and property tests (proptest).

#![allow(clippy::unwrap_used)] // tests may unwrap (helpers outside #[test] fns included)

use image::{GrayImage, Luma};
use microfid_threshold::{
    AdaptiveMethod, AdaptiveParams, AdaptiveThreshold, BoxFilter, GaussianBlur, ThresholdError,
    ThresholdType, adaptive_threshold, adaptive_threshold_into, box_filter, box_filter_into,
    gaussian_blur, gaussian_blur_into,
};
use proptest::prelude::*;

/// Independent brute-force reference of OpenCV's MEAN_C: exact window sum over the replicated
/// border, mean rounded to nearest (exact for the odd windows used here, see the unit tests of
/// the box filter), then `src - mean > -ceil(C)` (binary) / `<= -floor(C)` (inverse).
fn reference_mean_c(
    src: &GrayImage,
    block: u32,
    c: f64,
    ttype: ThresholdType,
    maxv: u8,
) -> GrayImage {
    let (w, h) = (src.width() as i64, src.height() as i64);
    let rx = if w == 1 { 0 } else { i64::from(block / 2) };
    let ry = if h == 1 { 0 } else { i64::from(block / 2) };
    let area = ((2 * rx + 1) * (2 * ry + 1)) as u64;
    GrayImage::from_fn(src.width(), src.height(), |x, y| {
        let mut s: u64 = 0;
        for j in -ry..=ry {
            for i in -rx..=rx {
                let xx = (i64::from(x) + i).clamp(0, w - 1) as u32;
                let yy = (i64::from(y) + j).clamp(0, h - 1) as u32;
                s += u64::from(src.get_pixel(xx, yy)[0]);
            }
        }
        let mean = ((2 * s + area) / (2 * area)) as i64;
        let diff = i64::from(src.get_pixel(x, y)[0]) - mean;
        let pass = match ttype {
            ThresholdType::Binary => diff > -(c.ceil() as i64),
            ThresholdType::BinaryInv => diff <= -(c.floor() as i64),
        };
        Luma([if pass { maxv } else { 0 }])
    })
}

fn image_strategy(max_w: u32, max_h: u32) -> impl Strategy<Value = GrayImage> {
    (1..=max_w, 1..=max_h).prop_flat_map(|(w, h)| {
        proptest::collection::vec(any::<u8>(), (w * h) as usize)
            .prop_map(move |data| GrayImage::from_raw(w, h, data).unwrap())
    })
}

#[test]
fn hand_checked_bright_centre() {
    // 5 x 5 image of 100 with a 200 centre, block 3.
    let mut img = GrayImage::from_pixel(5, 5, Luma([100]));
    img.put_pixel(2, 2, Luma([200]));
    // Window of the centre and of its 8 neighbours: (8 * 100 + 200) / 9 = 111.1 -> 111.
    let mean = |c: f64, t: ThresholdType| {
        adaptive_threshold(&img, &AdaptiveParams::mean(3, c).with_type(t)).unwrap()
    };
    let b0 = mean(0.0, ThresholdType::Binary);
    assert_eq!(b0.get_pixel(2, 2)[0], 255); // 200 - 111 > 0
    assert_eq!(b0.get_pixel(1, 2)[0], 0); // 100 - 111 > 0 fails
    assert_eq!(b0.get_pixel(0, 0)[0], 0); // flat: 0 > 0 fails
    // C = 0.5: binary uses ceil -> 1: flat 0 > -1 passes; neighbours -11 > -1 fail.
    let b05 = mean(0.5, ThresholdType::Binary);
    assert_eq!(b05.get_pixel(0, 0)[0], 255);
    assert_eq!(b05.get_pixel(1, 1)[0], 0);
    // Inverse with C = 0.5 uses floor -> 0: diff <= 0 passes (flat and neighbours), centre fails.
    let i05 = mean(0.5, ThresholdType::BinaryInv);
    assert_eq!(i05.get_pixel(0, 0)[0], 255);
    assert_eq!(i05.get_pixel(1, 1)[0], 255);
    assert_eq!(i05.get_pixel(2, 2)[0], 0);
    // C = 12: neighbours -11 > -12 pass.
    assert_eq!(mean(12.0, ThresholdType::Binary).get_pixel(1, 1)[0], 255);
    // Same image, Gaussian 3 x 3 ([1 2 1]/4 squared): centre weight 4/16 ->
    // 100 + 100 * 4/16 = 125 at the centre, 100 + 100 * 2/16 = 112.5 -> 112 (half to even) at
    // edge neighbours, 106.25 -> 106 at diagonal neighbours.
    let mut g = AdaptiveThreshold::new(AdaptiveParams::gaussian(3, 0.0)).unwrap();
    let mut m = GrayImage::new(5, 5);
    g.local_mean_into(&img, &mut m).unwrap();
    assert_eq!(m.get_pixel(2, 2)[0], 125);
    assert_eq!(m.get_pixel(2, 1)[0], 112);
    assert_eq!(m.get_pixel(1, 1)[0], 106);
    assert_eq!(m.get_pixel(0, 0)[0], 100);
}

#[test]
fn max_value_is_used() {
    let img = GrayImage::from_pixel(4, 4, Luma([50]));
    let mut p = AdaptiveParams::mean(3, 1.0);
    p.max_value = 7;
    let out = adaptive_threshold(&img, &p).unwrap();
    assert!(out.pixels().all(|q| q[0] == 7));
}

#[test]
fn parameter_errors() {
    let img = GrayImage::new(8, 8);
    let check = |p: AdaptiveParams| adaptive_threshold(&img, &p).unwrap_err();
    assert_eq!(
        check(AdaptiveParams::mean(4, 0.0)),
        ThresholdError::EvenBlockSize(4)
    );
    assert_eq!(
        check(AdaptiveParams::mean(1, 0.0)),
        ThresholdError::BlockSizeTooSmall(1)
    );
    assert!(matches!(
        check(AdaptiveParams::mean(4097, 0.0)),
        ThresholdError::KernelTooLarge { .. }
    ));
    assert!(matches!(
        check(AdaptiveParams::mean(3, f64::NAN)),
        ThresholdError::NonFiniteC(_)
    ));
    assert!(matches!(
        check(AdaptiveParams::gaussian(3, f64::INFINITY)),
        ThresholdError::NonFiniteC(_)
    ));
    let mut small = GrayImage::new(8, 7);
    assert!(matches!(
        adaptive_threshold_into(&img, &AdaptiveParams::mean(3, 0.0), &mut small),
        Err(ThresholdError::SizeMismatch { dst_height: 7, .. })
    ));
    assert!(matches!(
        adaptive_threshold(&GrayImage::new(0, 0), &AdaptiveParams::mean(3, 0.0)),
        Err(ThresholdError::EmptyImage { .. })
    ));
    assert!(matches!(
        GaussianBlur::new(0, 0.0),
        Err(ThresholdError::NoKernelSize(_))
    ));
    assert!(matches!(
        GaussianBlur::new(6, 1.0),
        Err(ThresholdError::InvalidKernelSize(6))
    ));
    assert!(matches!(
        GaussianBlur::new(5, f64::NAN),
        Err(ThresholdError::InvalidSigma(_))
    ));
}

#[test]
fn struct_reuse_across_sizes() {
    // The same struct handles frames of different sizes (buffers are re-sized).
    let mut thr = AdaptiveThreshold::new(AdaptiveParams::mean(5, 2.0)).unwrap();
    for (w, h) in [(40, 30), (17, 90), (40, 30), (1, 1)] {
        let img = GrayImage::from_fn(w, h, |x, y| Luma([((x * 13 + y * 7) % 256) as u8]));
        let mut dst = GrayImage::new(w, h);
        thr.apply_into(&img, &mut dst).unwrap();
        assert_eq!(
            dst,
            reference_mean_c(&img, 5, 2.0, ThresholdType::Binary, 255)
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn mean_c_matches_brute_force(
        img in image_strategy(40, 40),
        half in 1_u32..8,
        c in -20.0_f64..20.0,
        inv in any::<bool>(),
        maxv in any::<u8>(),
    ) {
        let block = 2 * half + 1;
        let t = if inv { ThresholdType::BinaryInv } else { ThresholdType::Binary };
        let mut p = AdaptiveParams::mean(block, c).with_type(t);
        p.max_value = maxv;
        let ours = adaptive_threshold(&img, &p).unwrap();
        prop_assert_eq!(ours, reference_mean_c(&img, block, c, t, maxv));
    }

    #[test]
    fn filters_of_constant_images_are_constant(
        w in 1_u32..50, h in 1_u32..50, v in any::<u8>(), half in 0_u32..12, sigma in 0.0_f64..4.0,
    ) {
        let img = GrayImage::from_pixel(w, h, Luma([v]));
        let k = 2 * half + 1;
        prop_assert!(box_filter(&img, k, k).unwrap().pixels().all(|p| p[0] == v));
        prop_assert!(gaussian_blur(&img, k, sigma).unwrap().pixels().all(|p| p[0] == v));
        for method in [AdaptiveMethod::Mean, AdaptiveMethod::Gaussian] {
            let p = AdaptiveParams { method, block_size: k.max(3), ..AdaptiveParams::mean(3, 0.0) };
            let mut thr = AdaptiveThreshold::new(p).unwrap();
            let mut m = GrayImage::new(w, h);
            thr.local_mean_into(&img, &mut m).unwrap();
            prop_assert!(m.pixels().all(|q| q[0] == v), "{:?}", method);
        }
    }

    #[test]
    fn binary_and_inverse_are_complements_for_integer_c(
        img in image_strategy(30, 30), half in 1_u32..10, c in -10_i32..10, gauss in any::<bool>(),
    ) {
        let block = 2 * half + 1;
        let base = if gauss {
            AdaptiveParams::gaussian(block, f64::from(c))
        } else {
            AdaptiveParams::mean(block, f64::from(c))
        };
        let b = adaptive_threshold(&img, &base).unwrap();
        let i = adaptive_threshold(&img, &base.with_type(ThresholdType::BinaryInv)).unwrap();
        for (p, q) in b.pixels().zip(i.pixels()) {
            prop_assert_eq!(u16::from(p[0]) + u16::from(q[0]), 255);
        }
    }

    #[test]
    fn into_forms_equal_allocating_forms(
        img in image_strategy(30, 30), half in 1_u32..6, c in -5.0_f64..5.0, sigma in 0.0_f64..3.0,
    ) {
        let k = 2 * half + 1;
        let mut dst = GrayImage::new(img.width(), img.height());
        for p in [AdaptiveParams::mean(k, c), AdaptiveParams::gaussian(k, c)] {
            adaptive_threshold_into(&img, &p, &mut dst).unwrap();
            prop_assert_eq!(&dst, &adaptive_threshold(&img, &p).unwrap());
            let mut thr = AdaptiveThreshold::new(p).unwrap();
            thr.apply_into(&img, &mut dst).unwrap();
            prop_assert_eq!(&dst, &thr.apply(&img).unwrap());
        }
        box_filter_into(&img, k, 2 * k + 1, &mut dst).unwrap();
        prop_assert_eq!(&dst, &box_filter(&img, k, 2 * k + 1).unwrap());
        gaussian_blur_into(&img, k, sigma, &mut dst).unwrap();
        prop_assert_eq!(&dst, &gaussian_blur(&img, k, sigma).unwrap());
    }

    #[test]
    fn parallel_equals_serial(
        img in image_strategy(70, 160), half in 1_u32..30, c in -8.0_f64..8.0, sigma in 0.0_f64..5.0,
    ) {
        // Tall images (up to 160 rows) span several bands.
        let k = 2 * half + 1;
        for p in [AdaptiveParams::mean(k, c), AdaptiveParams::gaussian(k, c)] {
            let par = AdaptiveThreshold::new(p).unwrap().with_parallel(true).apply(&img).unwrap();
            let ser = AdaptiveThreshold::new(p).unwrap().with_parallel(false).apply(&img).unwrap();
            prop_assert_eq!(par, ser);
        }
        let par = BoxFilter::new(k, 3).unwrap().with_parallel(true).apply(&img).unwrap();
        let ser = BoxFilter::new(k, 3).unwrap().with_parallel(false).apply(&img).unwrap();
        prop_assert_eq!(par, ser);
        let par = GaussianBlur::new(k, sigma).unwrap().with_parallel(true).apply(&img).unwrap();
        let ser = GaussianBlur::new(k, sigma).unwrap().with_parallel(false).apply(&img).unwrap();
        prop_assert_eq!(par, ser);
    }
}
