//! What every picture shares. The solvers' colours are one list: the SVG plots of `miac
//! reproduce` and of sweeps, and the recordings, give the `i`-th solver that applies to a cell
//! the same colour, so a reader who knows BiLQR is blue in one knows it in the other. Black
//! (white on the viewer's dark background) is kept for the truth.

use plotters::style::RGBColor;
use plotters::style::colors::{BLUE, CYAN, GREEN, MAGENTA, RED};
use thiserror::Error;

/// A figure that plotters could not draw.
#[derive(Debug, Error)]
#[error("cannot draw {name}: {message}")]
pub struct PlotError {
    pub name: String,
    pub message: String,
}

/// A solver's colour and the colour's name, for keys that say it in words.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverColour {
    pub rgb: RGBColor,
    pub name: &'static str,
}

const ORANGE: RGBColor = RGBColor(230, 120, 0);

const SOLVER_COLOURS: [SolverColour; 6] = [
    SolverColour {
        rgb: BLUE,
        name: "blue",
    },
    SolverColour {
        rgb: RED,
        name: "red",
    },
    SolverColour {
        rgb: GREEN,
        name: "green",
    },
    SolverColour {
        rgb: MAGENTA,
        name: "magenta",
    },
    SolverColour {
        rgb: CYAN,
        name: "cyan",
    },
    SolverColour {
        rgb: ORANGE,
        name: "orange",
    },
];

/// The colour of the `index`-th solver, from 0; after the sixth the colours repeat.
pub fn solver_colour(index: usize) -> SolverColour {
    SOLVER_COLOURS[index % SOLVER_COLOURS.len()]
}
