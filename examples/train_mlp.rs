//! Trains a small MLP on a synthetic regression task through `backward()`, on the device
//! chosen by `XEMBODY_DEVICE` (cpu | gpu | gpu-soft | auto), and reports the loss drop.
//!
//! cargo run --release --example train_mlp [-- --steps 300]

use clap::Parser;
use std::time::Instant;
use xembody::nn::{Activation, Mlp, Sgd};
use xembody::rng::Rng;
use xembody::{Device, Result, Tensor};

/// Inputs x in [-1, 1]^4 and the target y = sin(3 x0) cos(2 x1) + x2 x3.
fn batch(rng: &mut Rng, n: usize, device: &Device) -> Result<(Tensor, Tensor)> {
    let mut xs = Vec::with_capacity(n * 4);
    let mut ys = Vec::with_capacity(n);
    for _ in 0..n {
        let x: Vec<f64> = (0..4).map(|_| rng.range(-1.0, 1.0)).collect();
        ys.push(((3.0 * x[0]).sin() * (2.0 * x[1]).cos() + x[2] * x[3]) as f32);
        xs.extend(x.iter().map(|&v| v as f32));
    }
    Ok((
        Tensor::from_vec(xs, &[n, 4], device)?,
        Tensor::from_vec(ys, &[n, 1], device)?,
    ))
}

/// Trains a small MLP through `backward()` and reports the validation loss drop.
#[derive(Parser)]
struct Args {
    /// Optimiser steps.
    #[arg(long, default_value_t = 300)]
    steps: usize,
}

fn main() -> std::process::ExitCode {
    xembody::cli::finish("train_mlp", run())
}

fn run() -> Result<()> {
    let steps = Args::parse().steps;
    let device = Device::from_env()?;
    println!("device: {}", device.describe());
    let mut rng = Rng::new(1);
    let mlp = Mlp::new("mlp", &[4, 64, 64, 1], Activation::Gelu, &mut rng, &device)?;
    let params = mlp.params();
    let mut opt = Sgd::new(0.05, 0.9);
    let (x_val, y_val) = batch(&mut Rng::new(2), 1024, &device)?;
    let val_loss = |mlp: &Mlp| -> Result<f32> { mlp.forward(&x_val)?.mse_loss(&y_val)?.item() };
    let initial = val_loss(&mlp)?;
    let bar = indicatif::ProgressBar::new(steps as u64);
    let start = Instant::now();
    for step in 0..steps {
        let (x, y) = batch(&mut rng, 256, &device)?;
        let loss = mlp.forward(&x)?.mse_loss(&y)?;
        let grads = loss.backward()?;
        opt.step(&params, &grads)?;
        if step % 25 == 0 {
            bar.set_message(format!("loss {:.4}", loss.item()?));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    let last = val_loss(&mlp)?;
    println!(
        "validation mse: {initial:.4} -> {last:.4} after {steps} steps ({:.2} ms/step, {})",
        1e3 * elapsed / steps as f64,
        device.describe()
    );
    if last.is_nan() || last >= initial {
        eprintln!("training did not lower the validation loss ({initial} -> {last})");
        std::process::exit(1);
    }
    Ok(())
}
