//! plan8 Cortex-M4F self-test: runs `plan8_core::selftest`'s plan (NWM configuration: 80
//! candidates × 3 rollouts × 8 steps × 4 MaskGIT steps, analytic world model) in static memory
//! and prints its fingerprint, which must equal the host's and aarch64's, plus the stack
//! high-water mark. Exits QEMU with success or failure through semihosting.
#![no_std]
#![no_main]

use core::ptr::addr_of_mut;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use plan8_core::maskgit::RolloutScratch;
use plan8_core::selftest;

/// Rollouts per world-model call on the board (the host uses 240; the plan is the same).
const BATCH: usize = 24;

static mut SCRATCH: RolloutScratch<
    { selftest::TOKENS },
    { selftest::HISTORY },
    BATCH,
    { selftest::WIDTH },
> = RolloutScratch::new();

const PAINT: u32 = 0xA5A5_5A5A;

unsafe extern "C" {
    static mut __sheap: u32;
    static _stack_start: u32;
}

/// Fills the unused stack (heap start up to 1 KiB below the current stack pointer) with a
/// pattern; returns the painted range.
fn paint_stack() -> (usize, usize) {
    let lo = addr_of_mut!(__sheap) as usize;
    let sp = cortex_m::register::msp::read() as usize;
    let hi = sp - 1024;
    let mut p = lo;
    while p < hi {
        // SAFETY: [lo, hi) lies between the end of .bss/.data and the live stack; nothing uses it.
        unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
    (lo, hi)
}

/// Lowest painted word that was overwritten: the deepest the stack went.
fn stack_high_water(lo: usize, hi: usize) -> usize {
    let mut p = lo;
    while p < hi {
        // SAFETY: same range as painted.
        if unsafe { core::ptr::read_volatile(p as *const u32) } != PAINT {
            break;
        }
        p += 4;
    }
    let top = core::ptr::addr_of!(_stack_start) as usize;
    top - p
}

#[entry]
fn main() -> ! {
    let (lo, hi) = paint_stack();
    // SAFETY: the only reference to SCRATCH, taken once in the single-threaded entry point.
    let scratch = unsafe { &mut *addr_of_mut!(SCRATCH) };
    let mut planner = match selftest::planner() {
        Ok(p) => p,
        Err(_) => fail("invalid self-test configuration"),
    };
    let mut model = selftest::model::<BATCH>();
    match selftest::reference_plan(&mut planner, &mut model, scratch) {
        Ok(plan) => {
            hprintln!(
                "plan8-selftest fingerprint {:016x} cost {:08x}",
                selftest::fingerprint(&plan),
                plan.cost.to_bits()
            );
            hprintln!(
                "plan8-m4 static scratch {} bytes, planner {} bytes, stack high-water {} bytes",
                RolloutScratch::<8, 4, BATCH, 39>::footprint_bytes(),
                plan8_core::CemPlanner::<80, 8>::footprint_bytes(),
                stack_high_water(lo, hi)
            );
            let ok = selftest::fingerprint(&plan) == selftest::EXPECTED_FINGERPRINT;
            debug::exit(if ok {
                debug::EXIT_SUCCESS
            } else {
                debug::EXIT_FAILURE
            });
        }
        Err(_) => fail("self-test plan failed"),
    }
    halt()
}

fn fail(why: &str) -> ! {
    hprintln!("plan8-m4 error: {}", why);
    debug::exit(debug::EXIT_FAILURE);
    halt()
}

/// Parks the core if the debugger did not end the run.
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    fail("panic")
}
