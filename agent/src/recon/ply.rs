//! PLY files (binary, little-endian) that MeshLab, CloudCompare, Open3D and Blender open: a
//! coloured point cloud, and planes as a coloured triangle mesh.

use crate::files::AtomicFile;
use anyhow::Result;
use glam::DVec3;
use std::io::Write;
use std::path::Path;

fn create(path: &Path) -> Result<AtomicFile> {
    Ok(AtomicFile::create(path)?)
}

fn vertex(out: &mut impl Write, p: DVec3, c: [u8; 3]) -> std::io::Result<()> {
    for v in [p.x, p.y, p.z] {
        out.write_all(&(v as f32).to_le_bytes())?;
    }
    out.write_all(&c)
}

/// Writes coloured points (m, world frame).
pub fn write_points(path: &Path, points: &[(DVec3, [u8; 3])]) -> Result<()> {
    let mut out = create(path)?;
    write!(
        out,
        "ply\nformat binary_little_endian 1.0\ncomment rescue robot reconstruction, metres, \
         x forward y left z up\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
         end_header\n",
        points.len()
    )?;
    for (p, c) in points {
        vertex(&mut out, *p, *c)?;
    }
    Ok(out.commit()?)
}

/// Writes planar polygons (each convex, in order) as a triangle mesh, each in its colour.
pub fn write_polygons(path: &Path, polygons: &[(Vec<DVec3>, [u8; 3])]) -> Result<()> {
    let mut out = create(path)?;
    let vertices: usize = polygons.iter().map(|(p, _)| p.len()).sum();
    let faces: usize = polygons
        .iter()
        .map(|(p, _)| p.len().saturating_sub(2))
        .sum();
    write!(
        out,
        "ply\nformat binary_little_endian 1.0\ncomment planes of a rescue robot reconstruction\n\
         element vertex {vertices}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         element face {faces}\nproperty list uchar int vertex_indices\nend_header\n"
    )?;
    for (polygon, colour) in polygons {
        for p in polygon {
            vertex(&mut out, *p, *colour)?;
        }
    }
    let mut first = 0i32;
    for (polygon, _) in polygons {
        // A fan over a convex polygon.
        for k in 1..polygon.len().saturating_sub(1) as i32 {
            out.write_all(&[3u8])?;
            for index in [first, first + k, first + k + 1] {
                out.write_all(&index.to_le_bytes())?;
            }
        }
        first += polygon.len() as i32;
    }
    Ok(out.commit()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::{DefaultElement, Property};

    fn float(e: &DefaultElement, key: &str) -> f32 {
        match e.get(key) {
            Some(Property::Float(v)) => *v,
            other => panic!("{key}: {other:?}"),
        }
    }

    #[test]
    fn a_ply_parser_reads_back_the_points_and_the_mesh() {
        let dir = tempfile::tempdir().unwrap();
        let points = vec![
            (DVec3::new(1.0, -2.0, 0.5), [255, 0, 10]),
            (DVec3::new(0.25, 0.0, 3.0), [1, 2, 3]),
        ];
        let cloud = dir.path().join("cloud.ply");
        write_points(&cloud, &points).unwrap();
        let parser = Parser::<DefaultElement>::new();
        let ply = parser
            .read_ply(&mut std::io::BufReader::new(
                std::fs::File::open(&cloud).unwrap(),
            ))
            .unwrap();
        let vertices = &ply.payload["vertex"];
        assert_eq!(vertices.len(), 2);
        assert_eq!(float(&vertices[0], "y"), -2.0);
        assert_eq!(float(&vertices[1], "z"), 3.0);
        assert_eq!(vertices[0].get("red"), Some(&Property::UChar(255)));

        let mesh = dir.path().join("planes.ply");
        let square = vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
        write_polygons(&mesh, &[(square, [0, 200, 0])]).unwrap();
        let ply = parser
            .read_ply(&mut std::io::BufReader::new(
                std::fs::File::open(&mesh).unwrap(),
            ))
            .unwrap();
        assert_eq!(ply.payload["vertex"].len(), 4);
        let faces = &ply.payload["face"];
        assert_eq!(faces.len(), 2);
        assert_eq!(
            faces[1].get("vertex_indices"),
            Some(&Property::ListInt(vec![0, 2, 3]))
        );
    }
}
