// A rock block (50 x 80 x 50 mm, the wave travels along -y) with a finite, non-persistent joint:
// a 25 x 25 mm square at mid-height, tilted 20 deg about x, that ends inside the rock.
// Used by block_finite_joint.toml; the physical names are what the scene refers to.
SetFactory("OpenCASCADE");

W = 0.050; H = 0.080;              // block width (x, z) and height (y) [m]
S = 0.025; tilt = 20 * Pi / 180;   // joint side and tilt

Box(1) = {0, 0, 0, W, H, W};
Rectangle(100) = {(W - S) / 2, (W - S) / 2, 0, S, S};      // in the xy plane ...
Rotate {{1, 0, 0}, {0, 0, 0}, Pi / 2} { Surface{100}; }       // ... into the xz plane (z <- y)
Translate {0, H / 2, 0} { Surface{100}; }
Rotate {{1, 0, 0}, {W / 2, H / 2, W / 2}, tilt} { Surface{100}; }

// embed the joint in the block (the volume stays one piece: the joint ends inside it)
BooleanFragments{ Volume{1}; Delete; }{ Surface{100}; Delete; }

e = 1e-6;
Physical Volume("rock") = Volume{:};
Physical Surface("joint") = Surface In BoundingBox{(W - S) / 2 - e, H / 2 - S, (W - S) / 2 - e,
                                                  (W + S) / 2 + e, H / 2 + S, (W + S) / 2 + e};
Physical Surface("top") = Surface In BoundingBox{-e, H - e, -e, W + e, H + e, W + e};
Physical Surface("bottom") = Surface In BoundingBox{-e, -e, -e, W + e, e, W + e};
Physical Surface("sides") = Surface In BoundingBox{-e, -e, -e, e, H + e, W + e};
Physical Surface("sides") += Surface In BoundingBox{W - e, -e, -e, W + e, H + e, W + e};
Physical Surface("sides") += Surface In BoundingBox{-e, -e, -e, W + e, H + e, e};
Physical Surface("sides") += Surface In BoundingBox{-e, -e, W - e, W + e, H + e, W + e};

Mesh.MeshSizeMax = 0.01;
