//! The flow solver's layer (beside `export`, above `mesh`): steady
//! incompressible flow on the hex O-grid. It holds no code yet; the layer
//! rule (`tests/layers.rs`) already places it.
