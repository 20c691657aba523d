//! Camera views change measurably with position and with heading, so that planning from
//! images is possible; and the walls tell the directions apart.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::f32::consts::FRAC_PI_2;

use plan8_sim_host::world::{Appearance, Landmark, LandmarkKind, Pattern, Rgb, Shape};
use plan8_sim_host::{CameraConfig, Frame, Pose, Renderer, World};

/// Mean absolute difference per channel value, 0–255.
fn diff(a: &Frame, b: &Frame) -> f64 {
    a.mean_abs_diff(b).unwrap()
}

#[test]
fn views_differ_with_heading() {
    let mut r = Renderer::new(CameraConfig::default()).unwrap();
    for seed in [1, 2, 3, 4, 5] {
        let world = World::generate(seed);
        let p = world.spawn_pose(0.2).unwrap();
        let base = r.render(&world, p).unwrap();
        for dyaw in [0.3, FRAC_PI_2, 3.0] {
            let turned = r
                .render(&world, Pose::new(p.x_m, p.y_m, p.yaw_rad + dyaw))
                .unwrap();
            let d = diff(&base, &turned);
            assert!(d > 8.0, "seed {seed}, turn {dyaw}: mean abs diff {d}");
        }
    }
}

#[test]
fn views_differ_with_position() {
    let mut r = Renderer::new(CameraConfig::default()).unwrap();
    for seed in [1, 2, 3, 4, 5] {
        let world = World::generate(seed);
        let p = world.spawn_pose(0.2).unwrap();
        let base = r.render(&world, p).unwrap();
        // A sideways step of 0.5 m (free or not: the camera renders any pose).
        let side = Pose::new(
            p.x_m - 0.5 * p.yaw_rad.sin(),
            p.y_m + 0.5 * p.yaw_rad.cos(),
            p.yaw_rad,
        );
        let d = diff(&base, &r.render(&world, side).unwrap());
        assert!(
            d > 4.0,
            "seed {seed}: sideways 0.5 m gives mean abs diff {d}"
        );
        // Even 0.1 m forward shows on the floor texture.
        let fwd = Pose::new(
            p.x_m + 0.1 * p.yaw_rad.cos(),
            p.y_m + 0.1 * p.yaw_rad.sin(),
            p.yaw_rad,
        );
        let d = diff(&base, &r.render(&world, fwd).unwrap());
        assert!(
            d > 1.0,
            "seed {seed}: forward 0.1 m gives mean abs diff {d}"
        );
    }
}

#[test]
fn the_four_walls_look_different_from_the_centre_of_an_empty_world() {
    let world = World::from_landmarks(3, vec![]).unwrap();
    let mut r = Renderer::new(CameraConfig::default()).unwrap();
    // From the centre, 10 m away, the walls fill rows 28..=33 around the horizon.
    let band = |f: &Frame| -> Vec<u8> { f.as_bytes()[28 * 64 * 3..34 * 64 * 3].to_vec() };
    let views: Vec<Vec<u8>> = (0..4)
        .map(|k| {
            band(
                &r.render(&world, Pose::new(10.0, 10.0, k as f32 * FRAC_PI_2))
                    .unwrap(),
            )
        })
        .collect();
    for i in 0..4 {
        for j in i + 1..4 {
            let d: f64 = views[i]
                .iter()
                .zip(&views[j])
                .map(|(&a, &b)| f64::from(a.abs_diff(b)))
                .sum::<f64>()
                / views[i].len() as f64;
            assert!(
                d > 40.0,
                "headings {i} and {j}: mean abs diff {d} in the wall band"
            );
        }
    }
}

fn green_box(height_m: f32) -> Landmark {
    Landmark {
        kind: LandmarkKind::Block,
        x_m: 10.0,
        y_m: 13.0,
        shape: Shape::Box {
            half_length_m: 1.0,
            half_width_m: 0.5,
            yaw_rad: 0.0,
        },
        height_m,
        appearance: Appearance {
            primary: Rgb([20, 200, 20]),
            secondary: Rgb([20, 200, 20]),
            pattern: Pattern::Solid,
        },
        twin_of: None,
    }
}

fn is_green(c: [u8; 3]) -> bool {
    c[1] > c[0] + 40 && c[1] > c[2] + 40
}

fn is_red(c: [u8; 3]) -> bool {
    c[0] > c[1] + 40 && c[0] > c[2] + 40
}

#[test]
fn a_tall_landmark_occludes_the_wall_behind_it_and_a_low_one_only_its_foot() {
    let mut r = Renderer::new(CameraConfig::default()).unwrap();
    let north = Pose::new(10.0, 10.0, FRAC_PI_2);
    let empty = r
        .render(&World::from_landmarks(0, vec![]).unwrap(), north)
        .unwrap();
    // Without landmarks the centre column shows the red north wall at the horizon.
    assert!(is_red(empty.pixel(32, 31).unwrap()));

    let tall = r
        .render(
            &World::from_landmarks(0, vec![green_box(3.0)]).unwrap(),
            north,
        )
        .unwrap();
    let column: Vec<[u8; 3]> = (0..64).map(|y| tall.pixel(32, y).unwrap()).collect();
    assert!(
        column.iter().all(|&c| !is_red(c)),
        "wall visible through the box"
    );
    assert!(is_green(column[31]));

    let low = r
        .render(
            &World::from_landmarks(0, vec![green_box(0.3)]).unwrap(),
            north,
        )
        .unwrap();
    // The 0.3 m box is below the 0.5 m camera: the wall shows above it, the box below.
    // At 2.5 m depth it covers rows 35..=37.
    assert!(is_red(low.pixel(32, 30).unwrap()));
    assert!(is_green(low.pixel(32, 36).unwrap()));
}

#[test]
fn renders_at_128_by_128() {
    let world = World::generate(9);
    let mut r = Renderer::new(CameraConfig::with_resolution(128, 128)).unwrap();
    let f = r.render(&world, world.spawn_pose(0.2).unwrap()).unwrap();
    assert_eq!((f.width(), f.height()), (128, 128));
    assert_eq!(f.as_bytes().len(), 128 * 128 * 3);
}
