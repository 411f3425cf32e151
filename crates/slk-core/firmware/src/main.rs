//! slk-core on a microcontroller: the `.slk` model in flash (chosen at build time with
//! `SLK_MODEL`), a fixed list of states encoded and framed, every frame printed in hex over
//! semihosting, then the program exits QEMU. `tests/firmware.rs` of the workspace runs it
//! under `qemu-system-arm -machine mps2-an386` and compares every byte with the host's.

#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprint, hprintln};
use slk_core::Model;
use slk_core::packet::{MAX_FRAME_LEN, write_latent_frame};

/// The model, in flash.
static MODEL_BYTES: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/model.slk"));

/// Number of states encoded.
const STATES: u16 = 64;

/// State k of the fixed list: arithmetic only, so host and device build the same f32 values.
fn state(k: u16) -> [f32; 4] {
    let t = f32::from(k) / f32::from(STATES);
    [2.0 * t - 1.0, 0.5 - t, 0.1 * t - 0.05, 0.2 * (0.5 - t) * t]
}

#[entry]
fn main() -> ! {
    let code = match run() {
        Ok(()) => debug::EXIT_SUCCESS,
        Err(()) => debug::EXIT_FAILURE,
    };
    debug::exit(code);
    #[allow(clippy::empty_loop)]
    loop {}
}

fn run() -> Result<(), ()> {
    let model = match Model::from_bytes(MODEL_BYTES) {
        Ok(m) => m,
        Err(_) => {
            hprintln!("error: the model in flash does not load");
            return Err(());
        }
    };
    let d = model.dims().d;
    let mut z = [0f32; 16];
    let mut frame = [0u8; MAX_FRAME_LEN];
    for k in 0..STATES {
        model.encode(&state(k), &mut z[..d]).map_err(|_| ())?;
        let n = write_latent_frame(k, &z[..d], &mut frame).map_err(|_| ())?;
        for b in &frame[..n] {
            hprint!("{:02x}", b);
        }
        hprintln!();
    }
    // Encodes alone, timed with SysTick on the core clock (25 MHz on mps2-an386; under QEMU's
    // `-icount shift=0` one instruction takes 1 ns, so a tick is 40 instructions).
    if let Some(mut p) = cortex_m::Peripherals::take() {
        p.SYST.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
        p.SYST.set_reload(0x00FF_FFFF);
        p.SYST.clear_current();
        p.SYST.enable_counter();
        let start = cortex_m::peripheral::SYST::get_current();
        for k in 0..STATES {
            model.encode(&state(k), &mut z[..d]).map_err(|_| ())?;
        }
        let ticks = start.wrapping_sub(cortex_m::peripheral::SYST::get_current()) & 0x00FF_FFFF;
        hprintln!("ticks {} for {} encodes", ticks, STATES);
    }
    hprintln!("done {}", STATES);
    Ok(())
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}
