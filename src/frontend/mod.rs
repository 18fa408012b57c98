//! The front end: what each frame is turned into before the window weighs it — point tracks
//! from the dense flow, the flow itself computed after the predicted motion's flow.

pub mod prediction;
pub mod tracks;
