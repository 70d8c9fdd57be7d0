//! Synthetic `*.ptx.mat`-like scans for the benchmarks: an `A` cell of x, y, z, intensity,
//! r, g, b columns, coordinates on a few walls quantised to millimetres like a real scanner.

use rp_mat::Value;

/// splitmix64: a tiny deterministic generator, enough for benchmark data.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn unit(i: u64, k: u64) -> f64 {
    (mix(i.wrapping_mul(8).wrapping_add(k)) >> 11) as f64 / (1u64 << 53) as f64
}

/// `n` points; colours as uint8 or, like some InLoc scans, as doubles.
#[allow(dead_code)] // each bench/example target uses part of this file
pub fn scan(n: usize, colours_as_double: bool) -> Value {
    let mm = |x: f64| (x * 1000.0).round() / 1000.0;
    let mut cols: Vec<Vec<f64>> = (0..7).map(|_| Vec::with_capacity(n)).collect();
    for i in 0..n as u64 {
        let (u, v) = (unit(i, 0) * 10.0, unit(i, 1) * 3.0);
        let (x, y, z) = match i % 4 {
            0 => (u, 0.0, v),
            1 => (u, 8.0, v),
            2 => (0.0, u * 0.8, v),
            _ => (u, u * 0.8, 0.0),
        };
        let noise = (unit(i, 2) - 0.5) * 0.004;
        cols[0].push(mm(x + noise));
        cols[1].push(mm(y - noise));
        cols[2].push(mm(z + noise));
        cols[3].push((unit(i, 3) * 0.5 + 0.25 * (i % 4) as f64 * 0.5).min(1.0));
        let shade = ((i % 4) * 50) as f64;
        for c in 0..3 {
            cols[4 + c].push((shade + unit(i, 4 + c as u64) * 60.0).floor());
        }
    }
    let mut items: Vec<Value> = Vec::with_capacity(7);
    for (k, c) in cols.into_iter().enumerate() {
        if k >= 4 && !colours_as_double {
            items.push(Value::column(c.into_iter().map(|x| x as u8).collect::<Vec<u8>>()));
        } else {
            items.push(Value::column(c));
        }
    }
    Value::cell_row(items)
}

/// Bytes of numeric payload in a scan value (what MB/s figures are relative to).
#[allow(dead_code)]
pub fn payload_bytes(v: &Value) -> u64 {
    let cell = v.as_cell().expect("scan is a cell");
    cell.data
        .iter()
        .map(|c| {
            let a = c.as_numeric().expect("numeric column");
            a.data.len() as u64
                * u64::from(match a.data {
                    rp_mat::NumericData::U8(_) => 1u8,
                    rp_mat::NumericData::F32(_) => 4,
                    _ => 8,
                })
        })
        .sum()
}
