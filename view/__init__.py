"""Live views of a run in Foxglove: the recorder's derived views and the raw bus
channels served over the Foxglove WebSocket protocol (by the Foxglove SDK)."""
