//! Support shared by the benchmark examples: a seeded noise source and what Linux's `/proc` says
//! about this process (CPU model, CPU time, peak memory). Each example uses some of it.
#![allow(dead_code)]

/// Uniform on [-0.5, 0.5), from the simulator's generator seeded with `seed`.
pub fn uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut rng = vrft::sim::Rng::new(seed);
    move || rng.uniform() - 0.5
}

/// The CPU's model name (`/proc/cpuinfo`), empty where unknown.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_string())
        })
        .unwrap_or_default()
}

/// Peak resident memory of this process, kB (`VmHWM` in `/proc/self/status`); None off Linux.
pub fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// CPU time (user + system) this process has used so far, s (`/proc/self/stat`, 100 ticks/s);
/// None off Linux. The machine is shared, so wall time overstates the cost.
pub fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // after the parenthesised command name: state (0), ppid, …, utime (11), stime (12)
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// CPU time this thread has run so far, s (`/proc/thread-self/schedstat`); None off Linux.
pub fn thread_cpu_s() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns / 1e9)
}
