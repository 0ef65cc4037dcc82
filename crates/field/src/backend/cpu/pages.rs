//! Transparent huge pages for the large parameter-sized buffers (hash tables, their gradients and Adam
//! moments). The encoding reads and scatters at random positions of tables of several MiB per level; with
//! 4 KiB pages nearly every such access also misses the TLB. Asking the kernel for 2 MiB pages is a hint only:
//! the values and every result stay the same whether or not it is granted.

/// Asks for huge pages over the 2 MiB-aligned part of `buf` (Linux: `madvise(MADV_HUGEPAGE)`, then
/// `MADV_COLLAPSE` for pages already touched). Returns whether the kernel accepted the advice; does nothing
/// (and returns false) elsewhere, for buffers under 4 MiB, or when `NEVSTEREO_NO_HUGEPAGES` is set.
pub fn advise_huge<T>(buf: &mut [T]) -> bool {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        // Linux UAPI value (not yet in the libc crate)
        const MADV_COLLAPSE: libc::c_int = 25;
        let bytes = std::mem::size_of_val(buf);
        if bytes < 2 * HUGE || std::env::var_os("NEVSTEREO_NO_HUGEPAGES").is_some() {
            return false;
        }
        let start = buf.as_mut_ptr() as usize;
        let a = start.div_ceil(HUGE) * HUGE;
        let b = (start + bytes) / HUGE * HUGE;
        if b <= a {
            return false;
        }
        // SAFETY: [a, b) lies inside `buf`'s allocation, which we borrow mutably; MADV_HUGEPAGE and
        // MADV_COLLAPSE change only how the kernel backs these pages, never their contents.
        let ok = unsafe { libc::madvise(a as *mut libc::c_void, b - a, libc::MADV_HUGEPAGE) } == 0;
        if ok {
            // SAFETY: as above.
            let collapsed = unsafe { libc::madvise(a as *mut libc::c_void, b - a, MADV_COLLAPSE) } == 0;
            tracing::debug!("huge pages advised for {} MiB (collapse {})", (b - a) >> 20, collapsed);
        } else {
            tracing::debug!("madvise(MADV_HUGEPAGE) refused for {} MiB", (b - a) >> 20);
        }
        ok
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = buf;
        false
    }
}
