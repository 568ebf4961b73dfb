//! Process-wide allocator settings for programs that build plans frame after frame.
//!
//! A plan is about 35 MB of fresh arrays at the default sizes (40,960 points). glibc hands
//! large blocks back to the kernel when they are freed (blocks above its mmap threshold are
//! unmapped; the top of the heap is trimmed), so the next frame's plan faults every page in
//! again: thousands of page faults per frame, a tenth of the plan's time on this project's
//! 2-core machine. [`retain_freed_memory`] asks glibc to keep freed memory for reuse instead.
//!
//! The library never calls it: it changes the whole process, so a program opts in, once, at
//! the start of `main` (the `vp2p` binary, the benches and the profiling examples do).

/// Asks the C allocator to keep freed memory: allocations up to 32 MB (glibc's largest mmap
/// threshold on 64-bit systems) come from the heap and the heap is trimmed only beyond 512 MB
/// of free space at its top. Returns whether the
/// settings were taken (only with glibc on Linux; elsewhere it does nothing and returns false).
pub fn retain_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // glibc's <malloc.h>: int mallopt(int param, int value); 1 on success.
        extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        const M_TRIM_THRESHOLD: i32 = -1;
        const M_MMAP_THRESHOLD: i32 = -3;
        // SAFETY: mallopt only changes the allocator's thresholds; both values are within
        // glibc's documented ranges.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1 && mallopt(M_TRIM_THRESHOLD, 512 << 20) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn glibc_takes_the_settings() {
        let taken = super::retain_freed_memory();
        assert_eq!(taken, cfg!(all(target_os = "linux", target_env = "gnu")));
        // Allocation still works, above the old thresholds too.
        let v = vec![1u8; 64 << 20];
        assert_eq!(v.iter().map(|&x| x as usize).sum::<usize>(), 64 << 20);
    }
}
