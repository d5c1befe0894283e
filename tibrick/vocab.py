"""The shared vocabulary: every name tuple that more than one module uses, defined once.

The scene parser, the command line, the builders, the simulator, the theory and
the analysis all import these; none defines its own copy.  Order matters where a
default is the first entry (``PRECISIONS``: f64 first).
"""

METHODS = ("rbsm", "pds")                       # scene.method
PRECISIONS = ("f64", "f32")                     # scene.precision, --precision (default first)
ARCHS = ("cpu", "cuda", "auto")                 # --arch
PATTERNS = ("running_bond", "stack_bond", "hex_spheres")
BRICK_PATTERNS = ("running_bond", "stack_bond")
EDGE_STYLES = ("straight", "jagged")            # wall.edges
DOMAIN_SHAPES = ("circle", "rectangle")         # wall.shape (hex_spheres)
EDGES = ("bottom", "top", "left", "right")      # [boundary] keys, Model.edges
BOUNDARY_KINDS = ("free", "fixed", "absorbing")
ABSORBERS = ("layer", "viscous")                # boundary.absorber (default first)
PERIODIC_AXES = ("x", "y")
EXCITATION_KINDS = ("pulse", "release", "random", "ground")
GROUND_DOFS = ("both", "a1", "a2")              # [[excitation]] kind = "ground": the record's columns driven
FRAMES = ("relative", "total")                  # output.frame: outputs relative to the moving base, or total
DOFS = ("u1", "u2", "theta3")                   # per-body generalised coordinates, in this order
STRIPS = ("horizontal", "vertical")             # [analysis] strips
FIELDS = ("umag", "u1", "u2", "theta3", "hydrostatic", "max_shear")   # output.fields
STRAIN_FIELDS = ("hydrostatic", "max_shear")   # the fields that need the neighbour table (strains)
SIGNED_FIELDS = ("u1", "u2", "theta3", "hydrostatic")
FIELD_UNITS = {"umag": "m", "u1": "m", "u2": "m", "theta3": "rad", "hydrostatic": "", "max_shear": ""}  # strains: 1
ANIMATIONS = ("none", "mp4", "gif")
MODELS = ("gec", "cfste", "cfis")               # continuum forms
DISPERSION_MODELS = MODELS + ("pds",)           # dispersion relations: the continuum forms and PDS-FEM's own
                                                # Bloch dispersion (tibrick dispersion --model)
EXACT_MODEL = {"rbsm": "cfis", "pds": "pds"}    # scene.method -> the model that is its exact discrete dispersion
BRANCHES = ("p", "s", "r")                      # dispersion branches (r: the rotational one)
WAVES = ("p", "s")                              # wave types of speeds and fronts
ENERGY_COLUMNS = ("t", "kinetic_u", "kinetic_theta", "potential", "dissipated", "total")   # energy.csv
ENERGY_EXTRA = ("work_base",)                   # energy.csv columns written only when they apply (ground motion)
LAYOUTS = ("aos", "soa", "vec", "lanes")                 # device storage of the per-body state
LAYOUT_CHOICES = ("auto",) + LAYOUTS                     # scene.layout: "auto" lets the run choose
OMEGA0_RATIO_MAX = 0.98      # damping.omega0_ratio at most this: G(omega0) is singular at omega_spin (Ch. 6)
