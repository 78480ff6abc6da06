//! Work over a list on a few threads, with the results in the list's order: a registration's
//! hypotheses, the FoundationPose crops. What each item gives depends only on the item, so the
//! results are the same on any number of threads.

/// `f` over `items` on up to `threads` threads, each with its own `state()` (a renderer, a
/// buffer), the results in the order of `items` ([`for_each_out`] into one slot per item).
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
    let mut results: Vec<Option<R>> = items.iter().map(|_| None).collect();
    let slots = results.iter_mut();
    for_each_out(items, slots, threads, state, |s, item, slot| {
        *slot = Some(f(s, item))
    });
    results
        .into_iter()
        .map(|r| r.expect("for_each_out works on every item"))
        .collect()
}

/// `f` over `items` and their `outputs` (one each, paired in order: the item's chunks of
/// output buffers) on up to `threads` threads, each with its own `state()`. The threads take
/// the next pair as they finish one, so uneven items (an ICP that converges early) share out
/// evenly; one thread, or one item, runs here without spawning. What `f` writes depends only
/// on the pair (and on `state` only as a cache), so the outputs are the same on any number of
/// threads.
pub fn for_each_out<T, O, S>(
    items: &[T],
    outputs: impl Iterator<Item = O> + Send,
    threads: usize,
    state: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, &T, O) + Sync,
) where
    T: Sync,
    O: Send,
{
    let threads = threads.clamp(1, items.len().max(1));
    let pairs = std::sync::Mutex::new(items.iter().zip(outputs));
    let work = || {
        let mut s = state();
        loop {
            // The lock is held only to take the next pair.
            let next = pairs.lock().unwrap_or_else(|e| e.into_inner()).next();
            let Some((item, out)) = next else {
                return;
            };
            f(&mut s, item, out);
        }
    };
    std::thread::scope(|scope| {
        let handles: Vec<_> = (1..threads).map(|_| scope.spawn(work)).collect();
        work();
        for h in handles {
            if let Err(panic) = h.join() {
                std::panic::resume_unwind(panic);
            }
        }
    });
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

    #[test]
    fn each_output_gets_its_items_work_on_any_number_of_threads() {
        let items: Vec<u64> = (0..257).collect();
        let f = |calls: &mut usize, x: &u64, out: &mut [u64]| {
            *calls += 1;
            for (j, o) in out.iter_mut().enumerate() {
                *o = (0..(x % 7) * 300).fold(*x + j as u64, |a, b| a.wrapping_mul(31) ^ b);
            }
        };
        let mut one = vec![0u64; 3 * items.len()];
        for_each_out(&items, one.chunks_mut(3), 1, || 0usize, f);
        for threads in [2, 3, 16, 1000] {
            let mut again = vec![7u64; 3 * items.len()];
            for_each_out(&items, again.chunks_mut(3), threads, || 0usize, f);
            assert_eq!(again, one, "{threads} threads");
        }
        for_each_out(&[] as &[u64], one.chunks_mut(3), 4, || 0usize, f);
    }
}
