//! The one switch between parallel and sequential execution.
//!
//! With the `full` feature the work runs on rayon's pool; without it (the
//! inference build) everything runs on the calling thread. Callers only split
//! work whose results are combined in a fixed order, so the bits do not depend
//! on the thread count.

/// Runs `f` on a thread of the pool and returns its result: called from
/// outside the pool (the caller's own thread), every [`join`] inside `f` would
/// otherwise hand its work to the pool and sleep on a futex until it is done,
/// and the pool's threads would fall asleep between joins. Inside, the joins
/// stay among the pool's threads, which is what a forward or backward pass
/// with several joins wants: one hand-off per pass instead of one per join.
/// Inside the pool already, or with one thread, `f` runs right here.
pub fn in_pool<R, F>(f: F) -> R
where
    F: FnOnce() -> R + Send,
    R: Send,
{
    #[cfg(feature = "full")]
    {
        if rayon::current_num_threads() <= 1 || rayon::current_thread_index().is_some() {
            return f();
        }
        rayon::scope(|_| f())
    }
    #[cfg(not(feature = "full"))]
    {
        f()
    }
}

/// Chunk length that splits `n` elements of an element-wise pass in two for
/// the two threads, or keeps them whole when a half would take a few
/// microseconds (less than a hand-off). Element-wise passes have the same bits
/// however they are split.
pub fn halves(n: usize) -> usize {
    n.div_ceil(2).max(1 << 14)
}

/// `y[i] = v` for every element, in [`halves`].
pub fn fill<T: Copy + Send + Sync>(y: &mut [T], v: T) {
    for_each_chunk_mut(y, halves(y.len()), |_, y| y.fill(v));
}

/// Runs `a` and `b`, possibly in parallel, and returns both results.
pub fn join<A, B, RA, RB>(a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    #[cfg(feature = "full")]
    {
        // With one thread there is nothing to run side by side, and a join
        // from outside the pool (the caller's own thread) would hand the work
        // to the pool's thread and sleep until it is done: a futex wake-up and
        // wait per call, several per forward pass.
        if rayon::current_num_threads() <= 1 {
            return (a(), b());
        }
        rayon::join(a, b)
    }
    #[cfg(not(feature = "full"))]
    {
        (a(), b())
    }
}

/// Calls `f(i, chunk)` for each `chunk_len`-sized chunk of `data`, possibly in
/// parallel.
pub fn for_each_chunk_mut<T, F>(data: &mut [T], chunk_len: usize, f: F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Send + Sync,
{
    #[cfg(feature = "full")]
    {
        use rayon::prelude::*;
        // One chunk (B = 1) or one thread: no hand-off to the pool (see `join`).
        if data.len() <= chunk_len || rayon::current_num_threads() <= 1 {
            data.chunks_mut(chunk_len)
                .enumerate()
                .for_each(|(i, c)| f(i, c));
            return;
        }
        data.par_chunks_mut(chunk_len)
            .enumerate()
            .for_each(|(i, c)| f(i, c));
    }
    #[cfg(not(feature = "full"))]
    {
        data.chunks_mut(chunk_len)
            .enumerate()
            .for_each(|(i, c)| f(i, c));
    }
}

/// Runs `f` once on every thread of the pool and once on the calling thread,
/// e.g. to reserve per-thread scratch before work that must not allocate.
pub fn on_every_thread<F: Fn() + Sync>(f: F) {
    #[cfg(feature = "full")]
    rayon::broadcast(|_| f());
    f();
}
