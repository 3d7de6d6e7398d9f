## octave_golden.m -- golden outputs for beadtrack-vision, using GNU Octave
## and its image package as an oracle for MATLAB image-processing semantics.
##
## Run from the repository root:
##     octave --no-gui --quiet scripts/golden/octave_golden.m
##
## Writes PNGs, CSVs and manifest.json under
##     crates/beadtrack-vision/tests/golden/octave/
## Everything is deterministic: inputs are generated here from fixed seeds
## (rand/randn 'state', i.e. Octave's Mersenne twister) and stored as PNG, so
## consumers never need to regenerate them.  See scripts/golden/README.md
## ("## Octave") for the semantic notes.

1;  # this file is a script that defines functions

## ---------------------------------------------------------------------------
## JSON writer (jsonencode in Octave 7 rounds doubles to 15 decimal places and
## flushes values < 1e-15 to 0, so we format every double with %.17g).
## ---------------------------------------------------------------------------

function s = jnum(x)
  x = double(x);
  if (isnan(x) || isinf(x))
    s = "null";
  elseif (x == fix(x) && abs(x) < 1e15)
    s = sprintf("%d", x);
  else
    s = sprintf("%.17g", x);
  endif
endfunction

function s = jstr(x)
  x = strrep(x, "\\", "\\\\");
  x = strrep(x, "\"", "\\\"");
  s = ["\"" x "\""];
endfunction

## Containers nested less than PRETTY levels deep are written one item a line.
function s = jenc(v, lvl = 0)
  PRETTY = 2;
  nl = lvl < PRETTY;
  ind = repmat("  ", 1, lvl + 1);
  ind0 = repmat("  ", 1, lvl);
  if (isstruct(v) && numel(v) == 1)
    keys = fieldnames(v);
    parts = cell(1, numel(keys));
    for i = 1:numel(keys)
      parts{i} = [jstr(keys{i}) ": " jenc(v.(keys{i}), lvl + 1)];
    endfor
    s = jjoin(parts, "{", "}", nl, ind, ind0);
  elseif (isstruct(v))
    parts = cell(1, numel(v));
    for i = 1:numel(v)
      parts{i} = jenc(v(i), lvl + 1);
    endfor
    s = jjoin(parts, "[", "]", nl, ind, ind0);
  elseif (iscell(v))
    parts = cell(1, numel(v));
    for i = 1:numel(v)
      parts{i} = jenc(v{i}, lvl + 1);
    endfor
    s = jjoin(parts, "[", "]", nl, ind, ind0);
  elseif (ischar(v))
    s = jstr(v);
  elseif (islogical(v) && isscalar(v))
    if (v) s = "true"; else s = "false"; endif
  elseif (isnumeric(v) || islogical(v))
    if (isempty(v))
      s = "[]";
    elseif (isscalar(v))
      s = jnum(v);
    elseif (isvector(v))
      s = ["[" strjoin(arrayfun(@jnum, v(:).', "UniformOutput", false), ",") "]"];
    else
      rows_ = cell(1, rows(v));
      for i = 1:rows(v)
        rows_{i} = ["[" strjoin(arrayfun(@jnum, v(i,:), "UniformOutput", false), ",") "]"];
      endfor
      s = ["[" strjoin(rows_, ",") "]"];
    endif
  else
    error("jenc: unsupported class %s", class(v));
  endif
endfunction

function s = jjoin(parts, open, close, nl, ind, ind0)
  if (isempty(parts))
    s = [open close];
  elseif (nl)
    s = [open "\n" ind strjoin(parts, [",\n" ind]) "\n" ind0 close];
  else
    s = [open strjoin(parts, ", ") close];
  endif
endfunction

## A numeric vector that must stay a JSON list even when it has 1 element.
function c = jlist(v)
  c = num2cell(double(v(:).'));
endfunction

## ---------------------------------------------------------------------------
## I/O helpers
## ---------------------------------------------------------------------------

function check_png(fn, expected_depth)
  fid = fopen(fn, "r");
  hdr = fread(fid, 26, "uint8=>double");
  fclose(fid);
  if (hdr(25) != expected_depth || hdr(26) != 0)
    error("check_png: %s has bit depth %d colour type %d", fn, hdr(25), hdr(26));
  endif
endfunction

## Writes IMG (uint8, uint16 or logical) to OUTDIR/REL and checks the round trip.
function rel = wpng(outdir, rel, img)
  fn = fullfile(outdir, rel);
  d = fileparts(fn);
  if (! exist(d, "dir"))
    mkdir(d);
  endif
  if (islogical(img))
    img = uint8(img) * 255;
  endif
  if (! (isa(img, "uint8") || isa(img, "uint16")))
    error("wpng: %s: unsupported class %s", rel, class(img));
  endif
  imwrite(img, fn);
  back = imread(fn);
  if (islogical(back))
    back = uint8(back) * 255;
  endif
  if (! strcmp(class(back), class(img)) || ! isequal(back, img))
    error("wpng: round trip failed for %s", rel);
  endif
  if (isa(img, "uint8"))
    check_png(fn, 8);
  else
    check_png(fn, 16);
  endif
endfunction

## ---------------------------------------------------------------------------
## Deterministic input generators
## ---------------------------------------------------------------------------

function I = gen_u8_uniform(sz, seed)
  rand("state", seed);
  I = uint8(floor(rand(sz) * 256));
endfunction

function I = gen_u16_uniform(sz, seed)
  rand("state", seed);
  I = uint16(floor(rand(sz) * 65536));
endfunction

function I = gen_range(sz, lo, hi, seed, cls)
  rand("state", seed);
  I = cast(lo + floor(rand(sz) * (hi - lo + 1)), cls);
endfunction

function I = gen_gauss(sz, mu, sigma, seed, cls)
  randn("state", seed);
  I = cast(round(mu + sigma * randn(sz)), cls);   # cast saturates
endfunction

## Two Gaussian populations, fraction FRAC from the first.
function I = gen_bimodal(sz, mu1, s1, mu2, s2, frac, seed, cls)
  rand("state", seed);
  randn("state", seed + 1000);
  pick = rand(sz) < frac;
  a = mu1 + s1 * randn(sz);
  b = mu2 + s2 * randn(sz);
  v = b;
  v(pick) = a(pick);
  I = cast(round(v), cls);
endfunction

## IR-like frame: smooth background ~BG counts, brighter band along a line
## through (cx, cy) at ANGLE_DEG (screen angle, counter-clockwise), Gaussian
## noise SIGMA, uint16.
function I = gen_ir(rows_, cols_, seed, angle_deg, cx, cy, bg, amp, width, sigma)
  randn("state", seed);
  [x, y] = meshgrid(1:cols_, 1:rows_);
  back = bg + 180 * sin(x / cols_ * pi) + 120 * (y / rows_) - 60 * cos(y / rows_ * 2 * pi);
  a = angle_deg * pi / 180;
  ## signed distance to the band centre line (direction (cos a, -sin a) in (x, y))
  d = -(x - cx) * sin(a) - (y - cy) * cos(a);
  band = amp * exp(-(d .^ 2) / (2 * width ^ 2));
  I = uint16(round(back + band + sigma * randn(rows_, cols_)));
endfunction

function I = ramp(sz, lo, hi, cls)
  [x, y] = meshgrid(1:sz(2), 1:sz(1));
  t = (x - 1 + (y - 1) * sz(2)) / max(1, prod(sz) - 1);
  I = cast(round(lo + t * (hi - lo)), cls);
endfunction

## Anti-aliased step edge: value HI where the signed distance along direction
## DIR_DEG (screen angle, counter-clockwise; i.e. the gradient direction) from
## the point (cx, cy) is positive, LO otherwise.  4x4 supersampling.
function I = gen_step(sz, dir_deg, cx, cy, lo, hi)
  ss = 4;
  [xs, ys] = meshgrid(((1:sz(2) * ss) - 0.5) / ss + 0.5, ((1:sz(1) * ss) - 0.5) / ss + 0.5);
  a = dir_deg * pi / 180;
  d = (xs - cx) * cos(a) - (ys - cy) * sin(a);
  f = double(d > 0);
  f = reshape(mean(mean(reshape(f, ss, sz(1), ss, sz(2)), 1), 3), sz);
  I = uint8(round(lo + (hi - lo) * f));
endfunction

function I = gen_disc(sz, cx, cy, r, lo, hi)
  ss = 4;
  [xs, ys] = meshgrid(((1:sz(2) * ss) - 0.5) / ss + 0.5, ((1:sz(1) * ss) - 0.5) / ss + 0.5);
  f = double((xs - cx) .^ 2 + (ys - cy) .^ 2 <= r ^ 2);
  f = reshape(mean(mean(reshape(f, ss, sz(1), ss, sz(2)), 1), 3), sz);
  I = uint8(round(lo + (hi - lo) * f));
endfunction

## Rotated rectangle (half lengths HL along ANGLE_DEG, HW across), anti-aliased.
function I = gen_rect(sz, cx, cy, hl, hw, angle_deg, lo, hi)
  ss = 4;
  [xs, ys] = meshgrid(((1:sz(2) * ss) - 0.5) / ss + 0.5, ((1:sz(1) * ss) - 0.5) / ss + 0.5);
  f = double(rect_mask(xs, ys, cx, cy, hl, hw, angle_deg));
  f = reshape(mean(mean(reshape(f, ss, sz(1), ss, sz(2)), 1), 3), sz);
  I = uint8(round(lo + (hi - lo) * f));
endfunction

## Pixel-centre masks.  Angles are screen angles (counter-clockwise, y up),
## like MATLAB's regionprops Orientation.
function m = rect_mask(x, y, cx, cy, hl, hw, angle_deg)
  a = angle_deg * pi / 180;
  u = (x - cx) * cos(a) - (y - cy) * sin(a);
  v = (x - cx) * sin(a) + (y - cy) * cos(a);
  m = abs(u) <= hl & abs(v) <= hw;
endfunction

function m = ellipse_mask(x, y, cx, cy, ra, rb, angle_deg)
  a = angle_deg * pi / 180;
  u = (x - cx) * cos(a) - (y - cy) * sin(a);
  v = (x - cx) * sin(a) + (y - cy) * cos(a);
  m = (u / ra) .^ 2 + (v / rb) .^ 2 <= 1;
endfunction

## 1-pixel line from (x1,y1) to (x2,y2) (1-based x = column, y = row), drawn
## by dense sampling and rounding; optional half width HW draws a thick line
## (all pixel centres within HW of the segment).
function bw = draw_line(bw, x1, y1, x2, y2, hw = 0)
  if (hw == 0)
    n = ceil(4 * max(abs(x2 - x1), abs(y2 - y1))) + 1;
    t = linspace(0, 1, n);
    xs = round(x1 + t * (x2 - x1));
    ys = round(y1 + t * (y2 - y1));
    ok = xs >= 1 & ys >= 1 & xs <= columns(bw) & ys <= rows(bw);
    bw(sub2ind(size(bw), ys(ok), xs(ok))) = true;
  else
    [x, y] = meshgrid(1:columns(bw), 1:rows(bw));
    dx = x2 - x1; dy = y2 - y1;
    L2 = dx ^ 2 + dy ^ 2;
    t = ((x - x1) * dx + (y - y1) * dy) / L2;
    t = min(max(t, 0), 1);
    d = hypot(x - (x1 + t * dx), y - (y1 + t * dy));
    bw(d <= hw) = true;
  endif
endfunction

## ---------------------------------------------------------------------------
## Sections
## ---------------------------------------------------------------------------

function [cases, inputs] = sec_stretchlim(outdir)
  cases = {};
  inputs = struct("name", {}, "img", {});
  ## uint8 inputs
  u8 = {
    "u8_uniform_16x16",   gen_u8_uniform([16 16], 1)
    "u8_uniform_24x32",   gen_u8_uniform([24 32], 2)
    "u8_uniform_48x48",   gen_u8_uniform([48 48], 3)
    "u8_uniform_40x64",   gen_u8_uniform([40 64], 4)
    "u8_uniform_80x96",   gen_u8_uniform([80 96], 5)
    "u8_uniform_8x8",     gen_u8_uniform([8 8], 6)
    "u8_narrow_100_140",  gen_range([32 32], 100, 140, 7, "uint8")
    "u8_narrow_50_60",    gen_range([20 30], 50, 60, 8, "uint8")
    "u8_narrow_200_255",  gen_range([30 20], 200, 255, 9, "uint8")
    "u8_narrow_0_10",     gen_range([16 24], 0, 10, 10, "uint8")
    "u8_bimodal_60_180",  gen_bimodal([48 64], 60, 10, 180, 12, 0.5, 11, "uint8")
    "u8_bimodal_30_220",  gen_bimodal([40 40], 30, 6, 220, 8, 0.8, 12, "uint8")
    "u8_bimodal_90_140",  gen_bimodal([32 48], 90, 5, 140, 5, 0.3, 13, "uint8")
    "u8_bimodal_tails",   gen_bimodal([64 64], 20, 15, 235, 15, 0.5, 14, "uint8")
    "u8_const_0",         zeros(12, 12, "uint8")
    "u8_const_128",       128 * ones(16, 10, "uint8")
    "u8_outliers",        u8_outliers()
    "u8_ramp",            ramp([16 16], 0, 255, "uint8")
    "u8_gauss_128_30",    gen_gauss([64 48], 128, 30, 15, "uint8")
    "u8_gauss_sat",       gen_gauss([40 40], 240, 25, 16, "uint8")
  };
  ## uint16 inputs
  u16 = {
    "u16_uniform_16x16",  gen_u16_uniform([16 16], 21)
    "u16_uniform_24x32",  gen_u16_uniform([24 32], 22)
    "u16_uniform_48x48",  gen_u16_uniform([48 48], 23)
    "u16_uniform_80x96",  gen_u16_uniform([80 96], 24)
    "u16_narrow_30000_31000", gen_range([32 32], 30000, 31000, 25, "uint16")
    "u16_narrow_0_300",   gen_range([24 24], 0, 300, 26, "uint16")
    "u16_narrow_65000_65535", gen_range([20 28], 65000, 65535, 27, "uint16")
    "u16_bimodal",        gen_bimodal([48 64], 15000, 2000, 45000, 3000, 0.5, 28, "uint16")
    "u16_bimodal_skew",   gen_bimodal([40 40], 8000, 500, 50000, 800, 0.9, 29, "uint16")
    "u16_const_0",        zeros(10, 12, "uint16")
    "u16_const_6000",     6000 * ones(16, 16, "uint16")
    "u16_const_65535",    65535 * ones(8, 8, "uint16")
    "u16_ramp",           ramp([32 32], 0, 65535, "uint16")
    "u16_gauss_6000_60",  gen_gauss([48 48], 6000, 60, 30, "uint16")
    "u16_ir_64x48_a",     gen_ir(48, 64, 31, 35, 32, 24, 6000, 900, 5, 60)
    "u16_ir_64x48_b",     gen_ir(48, 64, 32, -20, 30, 26, 5600, 1500, 4, 60)
    "u16_ir_96x80_a",     gen_ir(80, 96, 33, 10, 48, 40, 6200, 1200, 6, 60)
    "u16_ir_96x80_b",     gen_ir(80, 96, 34, 60, 50, 38, 5200, 2500, 8, 60)
    "u16_ir_14bit_full",  gen_range([32 40], 5000, 8000, 35, "uint16")
    "u16_outliers",       u16_outliers()
  };
  all_in = [u8; u16];
  for i = 1:rows(all_in)
    name = all_in{i, 1};
    I = all_in{i, 2};
    rel = wpng(outdir, ["stretchlim/" name ".png"], I);
    inputs(end+1) = struct("name", name, "img", I);
    tols = {[0.01 0.99]};
    if (any(strcmp(name, {"u8_uniform_48x48", "u8_narrow_100_140", "u8_bimodal_60_180", ...
                             "u8_ramp", "u8_outliers", "u8_const_128", "u16_uniform_48x48", ...
                             "u16_bimodal", "u16_ramp", "u16_ir_96x80_a", "u16_outliers", ...
                             "u16_const_6000"})))
      tols = {[0.01 0.99], [0.05 0.95], [0 1]};
    endif
    for k = 1:numel(tols)
      tol = tols{k};
      lh = stretchlim(I, tol);
      cases{end+1} = struct("input", rel, "class", class(I), "tol", tol, ...
                             "lowhigh", lh(:).', ...
                             "matches_matlab_cdf_rule", isequal(lh(:).', cdf_rule_lowhigh(I, tol)));
    endfor
  endfor
endfunction

## MATLAB's histogram formulation of stretchlim for integer images:
## cdf = cumsum(imhist(I, 2^bits)) / numel(I); low = first bin with
## cdf > tol(1), high = first bin with cdf >= tol(2); (bin - 1) / (nbins - 1);
## [0 1] when low == high.  Used only to flag agreement with Octave's
## sort-and-index implementation.
function lh = cdf_rule_lowhigh(I, tol)
  nb = double(intmax(class(I))) + 1;
  cnt = accumarray(double(I(:)) + 1, 1, [nb 1]);
  cdf = cumsum(cnt) / numel(I);
  lo = find(cdf > tol(1), 1, "first");
  hi = find(cdf >= tol(2), 1, "first");
  if (lo == hi)
    lh = [0 1];
  else
    lh = ([lo hi] - 1) / (nb - 1);
  endif
endfunction

function I = u8_outliers()
  ## mostly mid-grey with a few extreme pixels: tests the 1% tails exactly
  I = 120 * ones(20, 20, "uint8");
  rand("state", 17);
  I = I + uint8(floor(rand(20, 20) * 5));
  I(1:3) = 0;
  I(4) = 5;
  I(end-4:end) = 255;
endfunction

function I = u16_outliers()
  I = 6000 * ones(20, 20, "uint16");
  rand("state", 36);
  I = I + uint16(floor(rand(20, 20) * 300));
  I(1:4) = 100;
  I(end-3:end) = 60000;
endfunction

function cases = sec_imadjust(outdir, inputs)
  cases = {};
  ## {input name, [low_in high_in] or "auto", [low_out high_out], gamma}
  spec = {
    "u8_uniform_48x48",   [0.2 0.8],  [0 1],     1
    "u8_uniform_48x48",   [0.2 0.8],  [0 1],     0.5
    "u8_uniform_48x48",   [0.2 0.8],  [0 1],     2
    "u8_uniform_48x48",   [0.1 0.9],  [1 0],     1
    "u8_uniform_48x48",   [0.1 0.9],  [0.2 0.75], 1
    "u8_uniform_48x48",   [0.1 0.9],  [0.2 0.75], 2
    "u8_uniform_48x48",   [0.05 0.6], [0.75 0.12], 0.5
    "u8_uniform_48x48",   [0 1],      [0 1],     1
    "u8_uniform_48x48",   [0 0.8],    [0 1],     0.5
    "u8_uniform_48x48",   [0 0.8],    [0 1],     2
    "u8_uniform_48x48",   [0.2 1],    [0.15 0.85], 0.5
    "u8_narrow_100_140",  "auto",     [0 1],     1
    "u8_narrow_100_140",  "auto",     [0 1],     0.5
    "u8_narrow_100_140",  "auto",     [0 1],     2
    "u8_narrow_100_140",  [0.3 0.35], [0 1],     1
    "u8_bimodal_60_180",  "auto",     [0 1],     1
    "u8_bimodal_60_180",  [0.25 0.7], [0.15 0.85], 0.5
    "u8_bimodal_60_180",  [0.25 0.7], [1 0],     2
    "u8_ramp",            [0.2 0.8],  [0 1],     1
    "u8_ramp",            [0.2 0.8],  [0 1],     0.5
    "u8_ramp",            [0.2 0.8],  [0 1],     2
    "u8_ramp",            [0.1 0.9],  [0.2 0.75], 0.5
    "u8_gauss_128_30",    "auto",     [0 1],     1
    "u8_const_128",       "auto",     [0 1],     1
    "u8_gauss_sat",       "auto",     [0 1],     2
    "u16_uniform_48x48",  [0.2 0.8],  [0 1],     1
    "u16_uniform_48x48",  [0.2 0.8],  [0 1],     0.5
    "u16_uniform_48x48",  [0.2 0.8],  [0 1],     2
    "u16_uniform_48x48",  [0.1 0.9],  [1 0],     1
    "u16_uniform_48x48",  [0.1 0.9],  [0.2 0.75], 1
    "u16_uniform_48x48",  [0.05 0.6], [0.75 0.12], 0.5
    "u16_ramp",           [0.2 0.8],  [0 1],     1
    "u16_ramp",           [0.2 0.8],  [0 1],     0.5
    "u16_ramp",           [0.2 0.8],  [0 1],     2
    "u16_ramp",           [0.1 0.9],  [0.2 0.75], 2
    "u16_ramp",           [0 0.7],    [0 1],     0.5
    "u16_ramp",           [0 0.7],    [0 1],     2
    "u16_ir_64x48_a",     "auto",     [0 1],     1
    "u16_ir_64x48_a",     "auto",     [0 1],     0.5
    "u16_ir_64x48_a",     "auto",     [0 1],     2
    "u16_ir_96x80_b",     "auto",     [0 1],     1
    "u16_ir_96x80_b",     [5000 8000] / 65535, [0 1], 1
    "u16_ir_96x80_b",     [5000 8000] / 65535, [0 1], 0.5
    "u16_ir_14bit_full",  [5000 8000] / 65535, [0 1], 2
    "u16_gauss_6000_60",  "auto",     [0 1],     1
    "u16_bimodal",        "auto",     [0.15 0.85], 1
    "u16_const_6000",     "auto",     [0 1],     1
  };
  for i = 1:rows(spec)
    name = spec{i, 1};
    I = inputs(strcmp({inputs.name}, name)).img;
    in = spec{i, 2};
    if (ischar(in))
      in = stretchlim(I).';   # default tol [0.01 0.99]
    endif
    out = spec{i, 3};
    g = spec{i, 4};
    K = matlab_imadjust(I, in, out, g);
    err = NaN;
    try
      J = imadjust(I, in, out, g);
      if (! strcmp(class(J), class(I)))
        error("imadjust changed class");
      endif
      rel = wpng(outdir, sprintf("imadjust/%02d_%s.png", i, name), J);
      same = isequal(J, K);
      ndiff = nnz(J != K);
      maxdiff = max(abs(double(J(:)) - double(K(:))));
    catch e
      err = e.message;
      rel = NaN;
      same = false;
      ndiff = NaN;
      maxdiff = NaN;
    end_try_catch
    if (same)
      krel = rel;
    else
      krel = wpng(outdir, sprintf("imadjust/%02d_%s_matlab.png", i, name), K);
    endif
    cases{end+1} = struct("input", ["stretchlim/" name ".png"], "class", class(I), ...
                           "low_in", in(1), "high_in", in(2), ...
                           "low_out", out(1), "high_out", out(2), ...
                           "gamma", g, "output", rel, "octave_error", err, ...
                           "output_matlab", krel, "octave_matches_matlab", same, ...
                           "pixels_differing", ndiff, "max_abs_diff", maxdiff);
  endfor
endfunction

## MATLAB's documented imadjust for integer images: a LUT over
## linspace(0, 1, intmax - intmin + 1), input clamped to [low_in, high_in]
## BEFORE the gamma power, out = low_out + (high_out - low_out) * t .^ gamma,
## then im2uint8 / im2uint16 rounding.  Octave 7 / image 2.14 applies the
## power before clamping when [low_out high_out] is exactly [0 1] or [1 0],
## which differs for pixels below low_in when gamma != 1 (and errors for a
## non-integer gamma); this reference exposes those cases.
function K = matlab_imadjust(I, in, out, g)
  cls = class(I);
  n = double(intmax(cls)) - double(intmin(cls)) + 1;
  x = linspace(0, 1, n);
  t = (min(max(x, in(1)), in(2)) - in(1)) ./ (in(2) - in(1));
  lut = out(1) + (out(2) - out(1)) .* t .^ g;
  K = intlut(I, imcast(lut, cls));
endfunction

function [cases, frames] = sec_stretch_u8(outdir, inputs)
  cases = {};
  frames = struct("name", {}, "u16", {}, "u8", {}, "rel", {});
  ir1 = gen_ir(256, 320, 101, 30, 160, 128, 6000, 900, 10, 60);
  ir2 = gen_ir(256, 320, 102, -55, 150, 140, 5800, 1400, 14, 60);
  list = {
    "ir_frame1_320x256", ir1, true
    "ir_frame2_320x256", ir2, true
    "u16_ir_64x48_a",    [],  false
    "u16_ir_96x80_b",    [],  false
    "u16_uniform_48x48", [],  false
    "u16_bimodal",       [],  false
    "u16_const_6000",    [],  false
    "u16_outliers",      [],  false
  };
  for i = 1:rows(list)
    name = list{i, 1};
    if (list{i, 3})
      I = list{i, 2};
      in_rel = wpng(outdir, ["stretch_u8/" name ".png"], I);
    else
      I = inputs(strcmp({inputs.name}, name)).img;
      in_rel = ["stretchlim/" name ".png"];
    endif
    J = im2uint8(imadjust(I, stretchlim(I)));
    out_rel = wpng(outdir, ["stretch_u8/" name "_u8.png"], J);
    lh = stretchlim(I);
    cases{end+1} = struct("input", in_rel, "output", out_rel, "lowhigh", lh(:).');
    frames(end+1) = struct("name", name, "u16", I, "u8", J, "rel", out_rel);
  endfor
endfunction

function [cases, mf_frames] = sec_medfilt2(outdir, frames)
  cases = {};
  mf_frames = struct("name", {}, "img", {}, "rel", {});
  sp = gen_u8_uniform([32 32], 41);
  rand("state", 42);
  r = rand(32, 32);
  sp(r < 0.05) = 0;
  sp(r > 0.95) = 255;
  list = {
    "u8_3x3",          gen_u8_uniform([3 3], 43)
    "u8_4x5",          gen_u8_uniform([4 5], 44)
    "u8_5x3",          gen_u8_uniform([5 3], 45)
    "u8_8x8",          gen_u8_uniform([8 8], 46)
    "u8_12x16",        gen_u8_uniform([12 16], 47)
    "u8_32x32",        gen_u8_uniform([32 32], 48)
    "u8_48x64",        gen_u8_uniform([48 64], 49)
    "u8_const_200",    200 * ones(10, 12, "uint8")
    "u8_const_255",    255 * ones(6, 6, "uint8")
    "u8_ramp_16x16",   ramp([16 16], 0, 255, "uint8")
    "u8_saltpepper",   sp
    "u8_gauss_48x64",  gen_gauss([48 64], 128, 40, 50, "uint8")
    "u8_step_24x24",   gen_step([24 24], 20, 12.3, 12.7, 40, 210)
    "u8_disc_32x32",   gen_disc([32 32], 16.2, 15.8, 9, 30, 220)
    "u8_bimodal",      gen_bimodal([40 40], 30, 6, 220, 8, 0.8, 51, "uint8")
  };
  for i = 1:rows(list)
    name = list{i, 1};
    I = list{i, 2};
    in_rel = wpng(outdir, ["medfilt2/" name ".png"], I);
    J = medfilt2(I);
    out_rel = wpng(outdir, ["medfilt2/" name "_med.png"], J);
    cases{end+1} = struct("input", in_rel, "output", out_rel);
  endfor
  ## the IR frames after the stretch chain
  for i = 1:2
    J = medfilt2(frames(i).u8);
    out_rel = wpng(outdir, ["medfilt2/" frames(i).name "_u8_med.png"], J);
    cases{end+1} = struct("input", frames(i).rel, "output", out_rel);
    mf_frames(end+1) = struct("name", frames(i).name, "img", J, "rel", out_rel);
  endfor
endfunction

function cases = sec_graythresh(outdir, frames)
  cases = {};
  three = zeros(24, 24, "uint8");
  three(:, 1:8) = 40; three(:, 9:16) = 120; three(:, 17:24) = 230;
  three2 = zeros(20, 30, "uint8");
  three2(:) = 10; three2(1:5, :) = 100; three2(:, 25:30) = 250;
  two = 50 * ones(16, 16, "uint8"); two(5:12, 5:12) = 200;
  two2 = 0 * ones(12, 20, "uint8"); two2(:, 11:20) = 255;
  two3 = 100 * ones(20, 20, "uint8"); two3(1:3, 1:3) = 101;
  onepx = 10 * ones(9, 9, "uint8"); onepx(5, 5) = 250;
  list = {
    "bimodal_60_180",    gen_bimodal([48 64], 60, 10, 180, 12, 0.5, 61, "uint8")
    "bimodal_30_220",    gen_bimodal([40 40], 30, 6, 220, 8, 0.8, 62, "uint8")
    "bimodal_90_140",    gen_bimodal([32 48], 90, 5, 140, 5, 0.3, 63, "uint8")
    "bimodal_100_120",   gen_bimodal([64 64], 100, 8, 120, 8, 0.5, 64, "uint8")
    "bimodal_skew",      gen_bimodal([48 48], 50, 20, 200, 5, 0.95, 65, "uint8")
    "bimodal_wide",      gen_bimodal([96 80], 70, 25, 170, 25, 0.4, 66, "uint8")
    "uniform_16x16",     gen_u8_uniform([16 16], 67)
    "uniform_48x48",     gen_u8_uniform([48 48], 68)
    "uniform_96x96",     gen_u8_uniform([96 96], 69)
    "uniform_8x8",       gen_u8_uniform([8 8], 70)
    "narrow_100_140",    gen_range([32 32], 100, 140, 71, "uint8")
    "narrow_0_3",        gen_range([16 16], 0, 3, 72, "uint8")
    "two_level_50_200",  two
    "two_level_0_255",   two2
    "two_level_100_101", two3
    "one_pixel_outlier", onepx
    "three_value_cols",  three
    "three_value_mixed", three2
    "const_0",           zeros(10, 10, "uint8")
    "const_128",         128 * ones(10, 10, "uint8")
    "const_255",         255 * ones(10, 10, "uint8")
    "ramp_16x16",        ramp([16 16], 0, 255, "uint8")
    "ramp_10_20",        ramp([8 12], 10, 20, "uint8")
    "gauss_128_30",      gen_gauss([64 48], 128, 30, 73, "uint8")
    "gauss_sat",         gen_gauss([40 40], 240, 25, 74, "uint8")
    "step_48x48",        gen_step([48 48], 30, 24.3, 24.6, 60, 180)
    "disc_48x48",        gen_disc([48 48], 24.2, 23.7, 12, 40, 200)
  };
  for i = 1:rows(list)
    name = list{i, 1};
    I = list{i, 2};
    rel = wpng(outdir, ["graythresh/" name ".png"], I);
    cases{end+1} = gt_case(rel, I);
  endfor
  ## stretched IR frames (8-bit) and their median-filtered versions
  for i = 1:numel(frames)
    if (any(size(frames(i).u8) >= 256) || strcmp(frames(i).name, "u16_ir_96x80_b"))
      cases{end+1} = gt_case(frames(i).rel, frames(i).u8);
    endif
  endfor
endfunction

function c = gt_case(rel, I)
  [level, em] = graythresh(I);
  c = struct("input", rel, "level", level, "em", em);
endfunction

function cases = sec_edge_canny(outdir, mf_frames)
  cases = {};
  imgs = {};
  names = {};
  for k = 0:7
    a = 45 * k;
    names{end+1} = sprintf("step_%03ddeg_48x48", a);
    imgs{end+1} = gen_step([48 48], a, 24.3, 24.6, 60, 180);
  endfor
  names(end+1:end+4) = {"disc_r12_48x48", "disc_r20_64x64", "rect_axis_48x48", "rect_rot30_64x64"};
  imgs(end+1:end+4) = {gen_disc([48 48], 24.2, 23.7, 12, 40, 200), ...
                       gen_disc([64 64], 32.4, 31.6, 20, 200, 50), ...
                       gen_rect([48 48], 24.3, 23.8, 14, 8, 0, 50, 190), ...
                       gen_rect([64 64], 32.2, 31.9, 20, 9, 30, 70, 210)};
  for i = 1:numel(imgs)
    rel = wpng(outdir, ["edge_canny/" names{i} ".png"], imgs{i});
    cases = [cases, canny_cases(outdir, rel, names{i}, imgs{i})];
  endfor
  ## sigma variants
  I = imgs{9};
  rel = ["edge_canny/" names{9} ".png"];
  for s = [1 2]
    [bw, t] = edge(I, "canny", [], s);
    out = wpng(outdir, sprintf("edge_canny/%s_default_sigma%d.png", names{9}, s), bw);
    cases{end+1} = struct("input", rel, "thresh", NaN, "thresh_mode", "default", ...
                           "sigma", s, "output", out, "thresh_out", t(:).');
  endfor
  ## IR frames after stretch + medfilt2
  for i = 1:numel(mf_frames)
    cases = [cases, canny_cases(outdir, mf_frames(i).rel, [mf_frames(i).name "_u8_med"], mf_frames(i).img)];
  endfor
endfunction

function cases = canny_cases(outdir, rel, name, I)
  cases = {};
  t = graythresh(I);
  s = sqrt(2);
  ## default thresholds
  [bw, to] = edge(I, "canny");
  out = wpng(outdir, ["edge_canny/" name "_default.png"], bw);
  cases{end+1} = struct("input", rel, "thresh", NaN, "thresh_mode", "default", ...
                         "sigma", s, "output", out, "thresh_out", to(:).');
  ## [0.4 t, t]
  [bw, to] = edge(I, "canny", [0.4 * t, t]);
  out = wpng(outdir, ["edge_canny/" name "_pair.png"], bw);
  cases{end+1} = struct("input", rel, "thresh", [0.4 * t, t], "thresh_mode", "pair", ...
                         "sigma", s, "output", out, "thresh_out", to(:).');
  ## scalar t
  [bw, to] = edge(I, "canny", t);
  out = wpng(outdir, ["edge_canny/" name "_scalar.png"], bw);
  cases{end+1} = struct("input", rel, "thresh", t, "thresh_mode", "scalar", ...
                         "sigma", s, "output", out, "thresh_out", to(:).');
endfunction

function nh = default_nhood(H)
  ## the value houghpeaks computes when NHoodSize is not given (Octave source)
  nh = size(H) / 50 + 1;
  nh = 2 * ceil((nh - 1) / 2) + 1;
  nh = max(nh, 3);
endfunction

function cases = sec_hough(outdir, mf_frames)
  cases = {};
  ## Lines: endpoints are 1-based [x y] (x = column, y = row).
  b = false(64, 64);
  c1 = draw_line(b, 5, 20, 60, 20);                          # horizontal
  c2 = draw_line(b, 30, 4, 30, 61);                          # vertical
  c3 = draw_line(b, 6, 6, 58, 58);                           # 45 deg(down-right)
  c4 = draw_line(draw_line(b, 3, 18, 62, 20), 3, 46, 62, 44);  # near-horizontal, opposite tilts(theta ~ +-88)
  c5 = draw_line(draw_line(draw_line(false(80, 96), 5, 70, 90, 15), 10, 5, 30, 75), 4, 40, 92, 42);
  c6 = draw_line(draw_line(draw_line(draw_line(false(96, 96), 8, 8, 8, 88), 4, 50, 92, 50), 10, 90, 90, 10), 20, 4, 80, 92);
  dashed = false(48, 96);
  for x0 = 4:10:84
    dashed = draw_line(dashed, x0, 10 + 0.2 * x0, x0 + 5, 10 + 0.2 * (x0 + 5));
  endfor
  pair1 = draw_line(draw_line(false(80, 96), 4, 20, 92, 35, 1.0), 4, 42, 92, 57, 1.0);     # bead edges ~ -9.7 deg
  pair2 = draw_line(draw_line(false(96, 80), 30, 3, 32, 92, 1.0), 52, 3, 54, 92, 1.0);    # near-vertical bead
  pair3 = draw_line(draw_line(false(64, 96), 2, 24, 94, 23, 1.5), 2, 40, 94, 41, 1.5);    # near-horizontal thick pair, wraps
  s1 = draw_line(false(16, 16), 2, 3, 14, 12);
  s2 = draw_line(draw_line(false(20, 24), 2, 10, 22, 10), 12, 2, 12, 19);
  ## canny edges of the first IR frame (realistic bead-like input)
  ir_edges = edge(mf_frames(1).img, "canny");
  ## {name, BW, numpeaks, threshold factor (of max H), nhood ([] = default), fillgap, minlength, H csv?}
  spec = {
    "horizontal_64",      c1,     1, 0.5, [],      20, 40, false
    "vertical_64",        c2,     1, 0.5, [],      20, 40, false
    "diag45_64",          c3,     1, 0.5, [],      20, 40, false
    "near_horizontal_2",  c4,     4, 0.3, [],      5,  20, false
    "three_lines_80x96",  c5,     3, 0.3, [],      5,  20, false
    "four_lines_96",      c6,     4, 0.3, [],      5,  30, false
    "four_lines_96_nh11", c6,     6, 0.2, [11 11], 5,  30, false
    "dashed_fg3",         dashed, 1, 0.3, [],      3,  5,  false
    "dashed_fg10",        dashed, 1, 0.3, [],      10, 20, false
    "bead_pair_tilted",   pair1,  4, 0.3, [],      5,  30, false
    "bead_pair_vertical", pair2,  4, 0.3, [],      5,  30, false
    "bead_pair_wrap",     pair3,  4, 0.3, [],      5,  30, false
    "ir_frame1_edges",    ir_edges, 4, 0.3, [],    10, 40, false
    "small_16x16",        s1,     1, 0.5, [],      3,  5,  true
    "small_20x24",        s2,     2, 0.5, [],      3,  5,  true
  };
  for i = 1:rows(spec)
    name = spec{i, 1};
    BW = spec{i, 2};
    rel = wpng(outdir, ["hough/" name ".png"], BW);
    BW = imread(fullfile(outdir, rel)) > 0;   # use exactly what was stored
    [H, T, R] = hough(BW);
    numpeaks = spec{i, 3};
    thr = spec{i, 4} * max(H(:));
    nh = spec{i, 5};
    nh_default = isempty(nh);
    if (nh_default)
      nh = default_nhood(H);
      P = houghpeaks(H, numpeaks, "Threshold", thr);
      if (! isequal(P, houghpeaks(H, numpeaks, "Threshold", thr, "NHoodSize", nh)))
        error("default_nhood does not reproduce houghpeaks' default");
      endif
    else
      P = houghpeaks(H, numpeaks, "Threshold", thr, "NHoodSize", nh);
    endif
    fg = spec{i, 6};
    ml = spec{i, 7};
    if (isempty(P))
      L = struct([]);
    else
      L = houghlines(BW, T, R, P, "FillGap", fg, "MinLength", ml);
    endif
    lines_ = {};
    for k = 1:numel(L)
      lines_{end+1} = struct("point1", L(k).point1, "point2", L(k).point2, ...
                              "theta", L(k).theta, "rho", L(k).rho);
    endfor
    peaks_ = {};
    for k = 1:rows(P)
      peaks_{end+1} = P(k, :);
    endfor
    if (spec{i, 8})
      csv_rel = ["hough/" name "_H.csv"];
      dlmwrite(fullfile(outdir, csv_rel), H, ",");
    else
      csv_rel = NaN;   # -> null
    endif
    if (isempty(P))
      peak_H = {};
    else
      peak_H = jlist(H(sub2ind(size(H), P(:,1), P(:,2))));
    endif
    cases{end+1} = struct("input", rel, "theta_deg", T, "rho", R, ...
                           "H_size", size(H), "H_max", max(H(:)), "H_sum", sum(H(:)), ...
                           "H_csv", csv_rel, ...
                           "peaks", {peaks_}, "peak_H", {peak_H}, ...
                           "numpeaks", numpeaks, "threshold", thr, ...
                           "nhood", nh, "nhood_is_default", nh_default, ...
                           "lines", {lines_}, "fillgap", fg, "minlength", ml);
  endfor
endfunction

## Checks that Octave's hough() equals the closed-form accumulator described in
## the README (used there as the documented rule).  Returns the number of
## random images checked.
function n = hough_selfcheck()
  rand("state", 99);
  n = 0;
  for t = 1:25
    M = 5 + floor(rand * 60);
    N = 5 + floor(rand * 60);
    bw = rand(M, N) < 0.15;
    [H, T, R] = hough(bw);
    q = ceil(sqrt((M - 1) ^ 2 + (N - 1) ^ 2));
    if (! isequal(R, -q:q) || ! isequal(T, -90:89))
      error("hough_selfcheck: rho/theta vectors differ from the documented rule");
    endif
    G = zeros(numel(R), numel(T));
    [r, c] = find(bw);
    for k = 1:numel(T)
      to = (-T(k) + 90) * (pi / 180);
      b = floor(cos(to) * (r - 1) + sin(to) * (c - 1) + 0.5);
      G(:, k) = accumarray(b + q + 1, 1, [numel(R) 1]);
    endfor
    if (! isequal(G, H))
      error("hough_selfcheck: accumulator differs from the documented rule");
    endif
    n++;
  endfor
endfunction

## Reference Canny written from the README description of Octave's edge.m +
## nonmax_suppress.oct; checked against edge() on every golden Canny case.
function bw = canny_ref(I, thresh, sigma)
  I = im2double(I);
  [R, C] = size(I);
  n = 8 * ceil(sigma);
  g = exp(-(((0:n-1) - (n-1) / 2) .^ 2) / (2 * sigma ^ 2));
  g = g / sum(g);
  off = (1:n) - ceil(n / 2);          # tap k reads pixel i + off(k) (replicated border)
  J = zeros(R, C);
  for k = 1:n
    J += g(k) * I(:, min(max((1:C) + off(k), 1), C));
  endfor
  K = zeros(R, C);
  for k = 1:n
    K += g(k) * J(min(max((1:R) + off(k), 1), R), :);
  endfor
  Jx = (K(:, [1 1:C-1]) - K(:, [2:C C])) / 2;
  Jy = (K([1 1:R-1], :) - K([2:R R], :)) / 2;
  Es = sqrt(Jx .^ 2 + Jy .^ 2);
  if (max(Es(:)) > 0)
    Es = Es / max(Es(:));
  endif
  Eo = pi - mod(atan2(Jy, Jx) - pi, pi);
  if (isempty(thresh))
    t = mean(Es(:));
    thresh = [0.4 * t, t];
  elseif (numel(thresh) == 1)
    thresh = [0.4 * thresh, thresh];
  endif
  ## quantised direction: first of 0,45,90,135 deg with the smallest distance
  d = [0 45 90 135] * pi / 180;
  best = zeros(R, C);
  dist = pi * ones(R, C);
  for i = 1:4
    t = Eo - d(i);
    t(t > pi / 2) -= pi;
    t = abs(t);
    sel = t < dist;
    dist(sel) = t(sel);
    best(sel) = i - 1;
  endfor
  ## neighbour offsets [dr dc] compared by NMS (along the gradient) and
  ## followed by hysteresis (along the edge), per direction 0..3
  nms_off = {[0 -1; 0 1], [-1 1; 1 -1], [-1 0; 1 0], [-1 -1; 1 1]};
  hys_off = {[-1 0; 1 0], [-1 -1; 1 1], [0 -1; 0 1], [-1 1; 1 -1]};
  In = zeros(R, C);
  for r = 2:R-1
    for c = 2:C-1
      o = nms_off{best(r, c) + 1};
      v = Es(r, c);
      if (v > Es(r + o(1,1), c + o(1,2)) && v > Es(r + o(2,1), c + o(2,2)))
        In(r, c) = v;
      endif
    endfor
  endfor
  out = In > thresh(2);
  weak = In > thresh(1);
  changed = true;
  while (changed)
    grown = out;
    for i = 1:4
      P = out & best == i - 1;
      for j = 1:2
        dr = hys_off{i}(j, 1); dc = hys_off{i}(j, 2);
        Q = false(R, C);
        Q(max(1, 1 + dr):min(R, R + dr), max(1, 1 + dc):min(C, C + dc)) = ...
          P(max(1, 1 - dr):min(R, R - dr), max(1, 1 - dc):min(C, C - dc));
        grown |= Q & weak;
      endfor
    endfor
    changed = ! isequal(grown, out);
    out = grown;
  endwhile
  bw = out;
endfunction

function n = canny_selfcheck(outdir, cases)
  n = 0;
  for i = 1:numel(cases)
    c = cases{i};
    I = imread(fullfile(outdir, c.input));
    if (strcmp(c.thresh_mode, "default"))
      th = [];
    else
      th = c.thresh;
    endif
    bw = imread(fullfile(outdir, c.output)) > 0;
    if (! isequal(canny_ref(I, th, c.sigma), bw))
      error("canny_selfcheck: reference differs from edge() for %s", c.output);
    endif
    n++;
  endfor
endfunction

## medfilt2(I) == median of the 3x3 neighbourhood with zero padding.
function n = medfilt2_selfcheck(outdir, cases)
  n = 0;
  for i = 1:numel(cases)
    I = double(imread(fullfile(outdir, cases{i}.input)));
    O = imread(fullfile(outdir, cases{i}.output));
    [R, C] = size(I);
    P = zeros(R + 2, C + 2);
    P(2:end-1, 2:end-1) = I;
    S = zeros(R, C, 9);
    k = 0;
    for dr = 0:2
      for dc = 0:2
        S(:, :, ++k) = P((1:R) + dr, (1:C) + dc);
      endfor
    endfor
    if (! isequal(uint8(median(S, 3)), O))
      error("medfilt2_selfcheck: mismatch for %s", cases{i}.input);
    endif
    n++;
  endfor
endfunction

## MATLAB's closed-form ellipse moments (y axis flipped to point up), compared
## with the recorded Octave values; returns the largest differences.
function r = regionprops_formula_check(outdir, cases)
  r = struct("centroid", 0, "major", 0, "minor", 0, "orientation_mod180", 0);
  for i = 1:numel(cases)
    c = cases{i};
    bw = imread(fullfile(outdir, c.input)) > 0;
    [rr, cc] = find(bw);
    N = numel(rr);
    xb = mean(cc); yb = mean(rr);
    x = cc - xb; y = -(rr - yb);
    uxx = sum(x .^ 2) / N + 1/12;
    uyy = sum(y .^ 2) / N + 1/12;
    uxy = sum(x .* y) / N;
    common = sqrt((uxx - uyy) ^ 2 + 4 * uxy ^ 2);
    maj = 2 * sqrt(2) * sqrt(uxx + uyy + common);
    mnr = 2 * sqrt(2) * sqrt(uxx + uyy - common);
    if (uyy > uxx)
      num = uyy - uxx + sqrt((uyy - uxx) ^ 2 + 4 * uxy ^ 2); den = 2 * uxy;
    else
      num = 2 * uxy; den = uxx - uyy + sqrt((uxx - uyy) ^ 2 + 4 * uxy ^ 2);
    endif
    if (num == 0 && den == 0)
      ori = 0;
    else
      ori = (180 / pi) * atan(num / den);
    endif
    dori = abs(mod(ori - c.orientation_deg + 90, 180) - 90);
    if (c.major_axis_length - c.minor_axis_length < 1e-9)
      dori = 0;   # isotropic: orientation undefined
    endif
    r.centroid = max(r.centroid, max(abs([xb yb] - c.centroid)));
    r.major = max(r.major, abs(maj - c.major_axis_length));
    r.minor = max(r.minor, abs(mnr - c.minor_axis_length));
    r.orientation_mod180 = max(r.orientation_mod180, dori);
  endfor
endfunction

function cases = sec_regionprops(outdir)
  cases = {};
  sz = [64 64];
  [x, y] = meshgrid(1:sz(2), 1:sz(1));
  list = {};
  for a = -90:15:90
    list(end+1, :) = {sprintf("ellipse_%+03ddeg", a), ellipse_mask(x, y, 32.3, 31.7, 22, 8, a), a};
  endfor
  for a = -90:15:90
    list(end+1, :) = {sprintf("rect_%+03ddeg", a), rect_mask(x, y, 32.4, 32.2, 20, 5, a), a};
  endfor
  for a = [0 30 60 90 -20 -45 -75]
    L = 24;
    bw = draw_line(false(sz), 32 - L * cosd(a), 32 + L * sind(a), 32 + L * cosd(a), 32 - L * sind(a));
    list(end+1, :) = {sprintf("line_%+03ddeg", a), bw, a};
  endfor
  sq = false(sz); sq(20:34, 25:39) = true;
  list(end+1, :) = {"square_15", sq, NaN};
  list(end+1, :) = {"disc_r10", (x - 32) .^ 2 + (y - 32) .^ 2 <= 100, NaN};
  one = false(sz); one(10, 20) = true;
  list(end+1, :) = {"single_pixel", one, NaN};
  hbar = false(sz); hbar(30, 10:50) = true; hbar(31, 10:50) = true;
  list(end+1, :) = {"bar_2x41_horizontal", hbar, 0};
  list(end+1, :) = {"bar_41x2_vertical", hbar.', 90};
  for i = 1:rows(list)
    name = list{i, 1};
    bw = list{i, 2};
    rel = wpng(outdir, ["regionprops/" name ".png"], bw);
    bw = imread(fullfile(outdir, rel)) > 0;
    p = regionprops(bw, "Area", "Centroid", "Orientation", "MajorAxisLength", "MinorAxisLength");
    if (numel(p) != 1)
      error("regionprops: %s has %d regions", name, numel(p));
    endif
    cases{end+1} = struct("input", rel, "drawn_angle_deg", list{i, 3}, ...
                           "area", p.Area, "centroid", p.Centroid, ...
                           "orientation_deg", p.Orientation, ...
                           "major_axis_length", p.MajorAxisLength, ...
                           "minor_axis_length", p.MinorAxisLength);
  endfor
endfunction

function cases = sec_imfill(outdir)
  cases = {};
  sz = [32 32];
  [x, y] = meshgrid(1:sz(2), 1:sz(1));
  r2 = (x - 16.5) .^ 2 + (y - 16.5) .^ 2;
  ring = r2 <= 100 & r2 >= 49;
  two_holes = false(24, 40);
  two_holes(4:20, 4:18) = true; two_holes(8:16, 8:14) = false;
  two_holes(4:20, 22:36) = true; two_holes(10:12, 27:30) = false;
  border_open = false(24, 24);         # ring cut by the image border: "hole" touches border
  border_open(1:12, 6:18) = true; border_open(1:8, 9:15) = false;
  border_frame = false(20, 20);        # frame on the image border: interior is a hole
  border_frame([1 end], :) = true; border_frame(:, [1 end]) = true;
  nested = r2 <= 196 & r2 >= 144 | r2 <= 64 & r2 >= 25 | r2 <= 4;
  diag_leak = false(16, 16);           # hole connected to outside only diagonally
  diag_leak(4:12, 4:12) = true; diag_leak(6:10, 6:10) = false;
  diag_leak(5, 5) = false; diag_leak(4, 4) = false;  # diagonal chain 6,6 -> 5,5 -> 4,4 -> outside 3,3
  diag_leak2 = false(12, 12);          # 8-connected ring: background inside touches outside diagonally
  diag_leak2(3, 5:8) = true; diag_leak2(10, 5:8) = true; diag_leak2(5:8, 3) = true; diag_leak2(5:8, 10) = true;
  diag_leak2(4, 4) = true; diag_leak2(4, 9) = true; diag_leak2(9, 4) = true; diag_leak2(9, 9) = true;
  gap4 = false(16, 16);                # square outline with a 1-px 4-connected gap
  gap4(3:13, [3 13]) = true; gap4([3 13], 3:13) = true; gap4(8, 13) = false;
  list = {
    "ring_32",         ring
    "two_holes",       two_holes
    "border_open",     border_open
    "border_frame",    border_frame
    "nested_rings",    nested
    "diag_leak",       diag_leak
    "diag_ring_8conn", diag_leak2
    "outline_gap",     gap4
    "empty",           false(10, 10)
    "full",            true(10, 10)
    "random_blobs",    random_blobs()
  };
  for i = 1:rows(list)
    name = list{i, 1};
    bw = list{i, 2};
    rel = wpng(outdir, ["imfill/" name ".png"], bw);
    bw = imread(fullfile(outdir, rel)) > 0;
    f = imfill(bw, "holes");
    out = wpng(outdir, ["imfill/" name "_filled.png"], f);
    cases{end+1} = struct("input", rel, "output", out, "connectivity", 4);
  endfor
endfunction

function bw = random_blobs()
  rand("state", 111);
  bw = rand(40, 40) < 0.45;
  bw = medfilt2(bw);
endfunction

## ---------------------------------------------------------------------------
## Main
## ---------------------------------------------------------------------------

pkg load image

here = fileparts(mfilename("fullpath"));
root = fileparts(fileparts(here));
outdir = fullfile(root, "crates", "beadtrack-vision", "tests", "golden", "octave");
if (exist(outdir, "dir"))
  confirm_recursive_rmdir(false);
  rmdir(outdir, "s");
endif
mkdir(outdir);

iv = ver("image");
printf("octave %s, image %s -> %s\n", OCTAVE_VERSION, iv.Version, outdir);

m = struct();
m.generator = "scripts/golden/octave_golden.m";
m.octave_version = OCTAVE_VERSION;
m.image_pkg_version = iv.Version;
m.coordinates = "positions are Octave's raw 1-based values: x = column, y = row; hough peaks are 1-based [rho_index, theta_index] into H";
m.paths = "relative to this manifest's directory";

[m.stretchlim, inputs] = sec_stretchlim(outdir);       printf("stretchlim: %d\n", numel(m.stretchlim));
m.imadjust = sec_imadjust(outdir, inputs);             printf("imadjust: %d\n", numel(m.imadjust));
[m.stretch_u8, frames] = sec_stretch_u8(outdir, inputs); printf("stretch_u8: %d\n", numel(m.stretch_u8));
[m.medfilt2, mf_frames] = sec_medfilt2(outdir, frames); printf("medfilt2: %d\n", numel(m.medfilt2));
m.graythresh = sec_graythresh(outdir, frames);         printf("graythresh: %d\n", numel(m.graythresh));
m.edge_canny = sec_edge_canny(outdir, mf_frames);      printf("edge_canny: %d\n", numel(m.edge_canny));
m.hough = sec_hough(outdir, mf_frames);                printf("hough: %d\n", numel(m.hough));
m.hough_selfcheck_images = hough_selfcheck();
m.regionprops = sec_regionprops(outdir);               printf("regionprops: %d\n", numel(m.regionprops));
m.imfill = sec_imfill(outdir);                         printf("imfill: %d\n", numel(m.imfill));
m.selfchecks = struct( ...
  "hough_accumulator_rule_images", m.hough_selfcheck_images, ...
  "canny_reference_cases", canny_selfcheck(outdir, m.edge_canny), ...
  "medfilt2_zero_pad_median_cases", medfilt2_selfcheck(outdir, m.medfilt2), ...
  "regionprops_vs_matlab_formula_max_abs_diff", regionprops_formula_check(outdir, m.regionprops));
m = rmfield(m, "hough_selfcheck_images");
printf("selfchecks done\n");

fid = fopen(fullfile(outdir, "manifest.json"), "w");
fputs(fid, jenc(m));
fputs(fid, "\n");
fclose(fid);
printf("wrote %s\n", fullfile(outdir, "manifest.json"));
