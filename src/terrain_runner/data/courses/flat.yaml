# Flat ground, no obstacles: for running. Lengths in metres.
name: flat
description: Flat ground for running
start_height: 0.0
length: 50.0
width: 4.0
obstacles: []
