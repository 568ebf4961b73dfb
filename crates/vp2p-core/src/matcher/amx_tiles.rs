//! The AMX tile unit (Intel Advanced Matrix Extensions), for [`super::amx_argmax`]: whether
//! this process may use it, the tile configuration, and one kernel, a 32 x 32 block of f32
//! sums of bfloat16 products.
//!
//! Contract:
//! - [`available`]: the CPU reports AMX-TILE and AMX-BF16 (CPUID leaf 7) and Linux granted
//!   this process the tile data state (`arch_prctl(ARCH_REQ_XCOMP_PERM, XTILEDATA)`); asked
//!   once per process. Always false off Linux x86-64.
//! - [`Tiles::new`] loads the configuration on the calling thread (8 tiles of 16 rows x 64
//!   bytes) and releases the tile state when dropped; the kernel runs only through it, so a
//!   thread never runs a tile instruction unconfigured.
//! - [`Tiles::block_32x32`]: `out[r][n] = sum_k a[r][k] * b[n][k]` for 32 rows of `a` and 32
//!   columns `n`, `k < 32 * chunks`, products of bfloat16 accumulated in f32 by the tile unit.
//!   Layouts: `a` row-major bfloat16, row stride `a_stride` bytes (rows 16-31 start
//!   `16 * a_stride` bytes after row 0); `b` as packed tiles, 16 columns per group, group `g`'s
//!   chunk `kc` at u16 offset `(g * chunks + kc) * 512`, element `(n, k)` of the chunk at
//!   `(k / 2) * 32 + n * 2 + k % 2` (the pairs layout `TDPBF16PS` reads); `out` row-major
//!   32 x 32 f32.

use std::sync::OnceLock;

/// Whether the tile unit may be used (module header).
pub fn available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(detect)
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn detect() -> bool {
    let leaf0 = core::arch::x86_64::__cpuid(0);
    if leaf0.eax < 7 {
        return false;
    }
    let leaf7 = core::arch::x86_64::__cpuid_count(7, 0);
    let (amx_bf16, amx_tile) = (leaf7.edx & (1 << 22) != 0, leaf7.edx & (1 << 24) != 0);
    if !(amx_bf16 && amx_tile && std::is_x86_feature_detected!("avx512f")) {
        return false;
    }
    const SYS_ARCH_PRCTL: i64 = 158;
    const ARCH_REQ_XCOMP_PERM: i64 = 0x1023;
    const XFEATURE_XTILEDATA: i64 = 18;
    let ret: i64;
    // SAFETY: arch_prctl only changes which extended states this process may use; it reads
    // and writes no memory of ours. `syscall` clobbers rcx and r11.
    unsafe {
        std::arch::asm!(
            "syscall",
            inlateout("rax") SYS_ARCH_PRCTL => ret,
            in("rdi") ARCH_REQ_XCOMP_PERM,
            in("rsi") XFEATURE_XTILEDATA,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack)
        );
    }
    ret == 0
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn detect() -> bool {
    false
}

/// The tile state of the current thread, configured (module header).
pub struct Tiles {
    _not_send: std::marker::PhantomData<*const ()>,
}

#[repr(C, align(64))]
struct TileConfig([u8; 64]);

impl Tiles {
    /// Configures the tiles on this thread; `None` when [`available`] is false.
    pub fn new() -> Option<Self> {
        if !available() {
            return None;
        }
        #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
        {
            // Palette 1; tiles 0-7 all 16 rows of 64 bytes (bytes 16.. : u16 column widths,
            // bytes 48.. : row counts).
            let mut cfg = TileConfig([0; 64]);
            cfg.0[0] = 1;
            for t in 0..8 {
                cfg.0[16 + 2 * t] = 64;
                cfg.0[48 + t] = 16;
            }
            // SAFETY: the process holds the tile permission (`available`); the configuration
            // is a valid palette-1 layout, 64-byte aligned.
            unsafe {
                std::arch::asm!("ldtilecfg [{0}]", in(reg) cfg.0.as_ptr(), options(nostack, readonly))
            };
            Some(Self { _not_send: std::marker::PhantomData })
        }
        #[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
        None
    }

    /// The kernel (module header). `a` holds at least `32` rows of stride `a_stride` bytes,
    /// each `64 * chunks` bytes long; `b` at least two groups of `chunks` packed tiles;
    /// `out` 1,024 values.
    pub fn block_32x32(
        &self,
        a: &[u16],
        a_stride: usize,
        chunks: usize,
        b: &[u16],
        out: &mut [f32; 1024],
    ) {
        assert!(chunks > 0 && a_stride >= 64 * chunks && a_stride.is_multiple_of(2));
        assert!(a.len() * 2 >= 31 * a_stride + 64 * chunks, "a: 32 rows");
        assert!(b.len() >= 2 * chunks * 512, "b: two groups of packed tiles");
        #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
        // SAFETY: the tiles are configured on this thread (`self` exists only between
        // `ldtilecfg` and `tilerelease` and is not `Send`); every load reads 16 rows of 64
        // bytes within the slices checked above, every store writes 16 rows of 64 bytes
        // within `out` (row stride 128 bytes).
        unsafe {
            use std::arch::asm;
            asm!(
                "tilezero tmm0",
                "tilezero tmm1",
                "tilezero tmm2",
                "tilezero tmm3",
                options(nostack, nomem)
            );
            let a0 = a.as_ptr() as *const u8;
            let a1 = a0.add(16 * a_stride);
            let b0 = b.as_ptr() as *const u8;
            let b1 = b0.add(chunks * 1024);
            for kc in 0..chunks {
                asm!(
                    "tileloadd tmm4, [{a0} + {sa}*1]",
                    "tileloadd tmm5, [{a1} + {sa}*1]",
                    "tileloadd tmm6, [{b0} + {sb}*1]",
                    "tileloadd tmm7, [{b1} + {sb}*1]",
                    "tdpbf16ps tmm0, tmm4, tmm6",
                    "tdpbf16ps tmm1, tmm4, tmm7",
                    "tdpbf16ps tmm2, tmm5, tmm6",
                    "tdpbf16ps tmm3, tmm5, tmm7",
                    a0 = in(reg) a0.add(kc * 64),
                    a1 = in(reg) a1.add(kc * 64),
                    b0 = in(reg) b0.add(kc * 1024),
                    b1 = in(reg) b1.add(kc * 1024),
                    sa = in(reg) a_stride,
                    sb = in(reg) 64usize,
                    options(nostack, readonly)
                );
            }
            let o = out.as_mut_ptr();
            asm!(
                "tilestored [{o0} + {s}*1], tmm0",
                "tilestored [{o1} + {s}*1], tmm1",
                "tilestored [{o2} + {s}*1], tmm2",
                "tilestored [{o3} + {s}*1], tmm3",
                o0 = in(reg) o,
                o1 = in(reg) o.add(16),
                o2 = in(reg) o.add(16 * 32),
                o3 = in(reg) o.add(16 * 32 + 16),
                s = in(reg) 128usize,
                options(nostack)
            );
        }
    }
}

impl Drop for Tiles {
    fn drop(&mut self) {
        #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
        // SAFETY: releases the tile state this thread configured in `new`.
        unsafe {
            std::arch::asm!("tilerelease", options(nostack, nomem))
        };
    }
}
