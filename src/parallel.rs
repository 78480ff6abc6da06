//! Work over a list on a few threads, with the results in the list's order: a registration's
//! hypotheses, the FoundationPose crops. What each item gives depends only on the item, so the
//! results are the same on any number of threads.

use std::sync::atomic::{AtomicUsize, Ordering};

/// `f` over `items` on up to `threads` threads, each with its own `state()` (a renderer, a
/// buffer), the results in the order of `items`. The threads take the next item as they
/// finish one, so uneven items (an ICP that converges early) share out evenly. One thread,
/// or one item, runs here without spawning.
pub fn map<T, R, S>(
    items: &[T],
    threads: usize,
    state: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, &T) -> R + Sync,
) -> Vec<R>
where
    T: Sync,
    R: Send,
{
    let threads = threads.clamp(1, items.len().max(1));
    if threads == 1 {
        let mut s = state();
        return items.iter().map(|item| f(&mut s, item)).collect();
    }
    let next = AtomicUsize::new(0);
    let work = || {
        let mut s = state();
        let mut done = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(item) = items.get(i) else {
                return done;
            };
            done.push((i, f(&mut s, item)));
        }
    };
    let mut results: Vec<(usize, R)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (1..threads).map(|_| scope.spawn(work)).collect();
        let mut all = work();
        for h in handles {
            match h.join() {
                Ok(part) => all.extend(part),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        all
    });
    results.sort_unstable_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

/// The threads a stage uses by default: every core the process may run on.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_results_are_in_the_items_order_on_any_number_of_threads() {
        let items: Vec<u64> = (0..257).collect();
        // Uneven work, so that the threads finish out of order.
        let f = |calls: &mut usize, x: &u64| {
            *calls += 1;
            (0..(x % 7) * 1000).fold(*x, |a, b| a.wrapping_mul(31).wrapping_add(b))
        };
        let one = map(&items, 1, || 0usize, f);
        for threads in [2, 3, 16, 1000] {
            assert_eq!(map(&items, threads, || 0usize, f), one, "{threads} threads");
        }
        assert!(map(&[] as &[u64], 4, || 0usize, f).is_empty());
    }
}
