//! JSON payloads: numbers found by field name (nested objects `a.b`, arrays `a[i]`).

fn flatten_json(
    v: &serde_json::Value,
    path: &mut String,
    out: &mut Vec<(String, f64)>,
    depth: usize,
) {
    if depth > 64 {
        return;
    }
    match v {
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.push((path.clone(), x));
            }
        }
        serde_json::Value::Bool(b) => out.push((path.clone(), if *b { 1.0 } else { 0.0 })),
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let len = path.len();
                if !path.is_empty() {
                    path.push('.');
                }
                path.push_str(k);
                flatten_json(x, path, out, depth + 1);
                path.truncate(len);
            }
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a
                .iter()
                .enumerate()
                .take(crate::log::ros2msg::MAX_EMITTED_ELEMENTS)
            {
                let len = path.len();
                use std::fmt::Write as _;
                let _ = write!(path, "[{i}]");
                flatten_json(x, path, out, depth + 1);
                path.truncate(len);
            }
        }
        _ => {}
    }
}

/// Flattens a JSON message to `name → number` (nested objects `a.b`, arrays `a[i]`, booleans
/// 0/1; strings and nulls are left out).
///
/// # Errors
/// The serde_json error when the bytes are not JSON.
pub fn json_fields(payload: &[u8]) -> Result<Vec<(String, f64)>, serde_json::Error> {
    let v: serde_json::Value = serde_json::from_slice(payload)?;
    let mut out = Vec::new();
    flatten_json(&v, &mut String::new(), &mut out, 0);
    Ok(out)
}
