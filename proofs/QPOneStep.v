(** * The QP filter's one-step guarantee (proofs/qp_one_step.md).

    Plane vectors are pairs of reals [(x, y)].  The ego's reference point is [p], its action the
    displacement [a] over one frame.  The other vehicle's Minkowski box (the ego reference points at
    which the two boxes meet, docs/qp_filter.md section 2) is the axis-aligned box with centre [o] and
    half-widths [(hx, hy)]; over the frame the other vehicle moves by [u].  A distance row is a unit
    normal [n] and a bound [c] on [n . b] over the next frame's box; it reads
    [n . (p + a) - c >= d].

    - [row_guarantee]: if the action meets the row, every point of the next frame's box is at
      Euclidean distance [>= d] from the ego's next reference point, i.e. the two vehicles' boxes are at
      least [d] apart (the closest-point distance is the distance from [p + a] to the Minkowski box);
    - [box_support]: the bound [c] for a box is its support function
      [n . o + |n_x| hx + |n_y| hy] (the face rows are its four axis directions; a tangent row's
      [n . q] is the same number, by the projection property, in the written proof);
    - [one_step_constant_velocity]: the row built on the constant-velocity prediction [u = v]
      guarantees distance [>= d] when the other vehicle moves as modelled;
    - [one_step_within_limits]: the row built on the prediction tightened by the other vehicle's
      kinematic limits ([|u_x - v_x| <= ex], [|u_y - v_y| <= ey]) guarantees it for every motion
      within the limits.
    The ego's own kinematic-limit rows (bounds, rate and acceleration limits) only restrict [a]
    further: the guarantee holds for every action that meets the distance row, whatever else it meets.

    Written proof: proofs/qp_one_step.md.  Numerical test:
    tests/proofs/test_qp_one_step.py::test_one_step_guarantee_on_random_instances. *)

From Coq Require Import Reals Lra.
Open Scope R_scope.

Definition dot2 (nx ny vx vy : R) : R := nx * vx + ny * vy.

Definition in_box (ox oy hx hy bx by_ : R) : Prop := Rabs (bx - ox) <= hx /\ Rabs (by_ - oy) <= hy.

(** Cauchy-Schwarz in the plane, for a unit [n]: [n . v <= |v|]. *)
Lemma unit_dot_le_norm : forall nx ny vx vy, nx * nx + ny * ny = 1 ->
  dot2 nx ny vx vy <= sqrt (vx * vx + vy * vy).
Proof.
  intros nx ny vx vy Hn. unfold dot2.
  destruct (Rle_or_lt (nx * vx + ny * vy) 0) as [Hle|Hpos].
  - eapply Rle_trans; [exact Hle | apply sqrt_pos].
  - rewrite <- (sqrt_square (nx * vx + ny * vy)) by lra. apply sqrt_le_1_alt.
    (* Lagrange's identity: |n|^2 |v|^2 - (n . v)^2 = (n_x v_y - n_y v_x)^2 >= 0 *)
    assert (Hlag : (vx * vx + vy * vy) - (nx * vx + ny * vy) * (nx * vx + ny * vy)
                   = (nx * vy - ny * vx) * (nx * vy - ny * vx)).
    { transitivity ((nx * nx + ny * ny) * (vx * vx + vy * vy) - (nx * vx + ny * vy) * (nx * vx + ny * vy)).
      - rewrite Hn. ring.
      - ring. }
    pose proof (Rle_0_sqr (nx * vy - ny * vx)). unfold Rsqr in *. lra.
Qed.

(** The row's guarantee: if [n . (p + a) - c >= d] and [c] bounds [n . b] on the box, every point of the
    box is at distance [>= d] from [p + a]. *)
Theorem row_guarantee : forall nx ny c d px py ax ay (B : R -> R -> Prop),
  nx * nx + ny * ny = 1 -> 0 <= d ->
  (forall bx by_, B bx by_ -> dot2 nx ny bx by_ <= c) ->
  dot2 nx ny (px + ax) (py + ay) - c >= d ->
  forall bx by_, B bx by_ -> d <= sqrt ((px + ax - bx) * (px + ax - bx) + (py + ay - by_) * (py + ay - by_)).
Proof.
  intros nx ny c d px py ax ay B Hn Hd Hc Hrow bx by_ Hb.
  eapply Rle_trans; [|apply (unit_dot_le_norm nx ny); exact Hn].
  specialize (Hc bx by_ Hb). unfold dot2 in *. lra.
Qed.

(** The support function of a box: [n . b <= n . o + |n_x| hx + |n_y| hy] on the box. *)
Lemma box_support : forall nx ny ox oy hx hy bx by_, in_box ox oy hx hy bx by_ ->
  dot2 nx ny bx by_ <= dot2 nx ny ox oy + Rabs nx * hx + Rabs ny * hy.
Proof.
  intros nx ny ox oy hx hy bx by_ [Hx Hy]. unfold dot2.
  assert (Ex : nx * (bx - ox) <= Rabs nx * hx).
  { eapply Rle_trans; [apply Rle_abs|]. rewrite Rabs_mult.
    apply Rmult_le_compat_l; [apply Rabs_pos | exact Hx]. }
  assert (Ey : ny * (by_ - oy) <= Rabs ny * hy).
  { eapply Rle_trans; [apply Rle_abs|]. rewrite Rabs_mult.
    apply Rmult_le_compat_l; [apply Rabs_pos | exact Hy]. }
  lra.
Qed.

(** ... and it is attained (so the row is the tightest half-plane with normal [n]). *)
Lemma box_support_attained : forall nx ny ox oy hx hy, 0 <= hx -> 0 <= hy ->
  exists bx by_, in_box ox oy hx hy bx by_ /\
    dot2 nx ny bx by_ = dot2 nx ny ox oy + Rabs nx * hx + Rabs ny * hy.
Proof.
  intros nx ny ox oy hx hy Hx Hy.
  destruct (Rle_dec 0 nx) as [Hnx|Hnx]; destruct (Rle_dec 0 ny) as [Hny|Hny].
  - exists (ox + hx), (oy + hy). unfold in_box, dot2.
    replace (ox + hx - ox) with hx by ring. replace (oy + hy - oy) with hy by ring.
    rewrite ?Rabs_Ropp, (Rabs_right hx), (Rabs_right hy), (Rabs_right nx), (Rabs_right ny) by lra.
    split; [split; lra | ring].
  - exists (ox + hx), (oy - hy). unfold in_box, dot2.
    replace (ox + hx - ox) with hx by ring. replace (oy - hy - oy) with (- hy) by ring.
    rewrite ?Rabs_Ropp, (Rabs_right hx), (Rabs_right hy), (Rabs_right nx), (Rabs_left ny) by lra.
    split; [split; lra | ring].
  - exists (ox - hx), (oy + hy). unfold in_box, dot2.
    replace (ox - hx - ox) with (- hx) by ring. replace (oy + hy - oy) with hy by ring.
    rewrite ?Rabs_Ropp, (Rabs_right hx), (Rabs_right hy), (Rabs_left nx), (Rabs_right ny) by lra.
    split; [split; lra | ring].
  - exists (ox - hx), (oy - hy). unfold in_box, dot2.
    replace (ox - hx - ox) with (- hx) by ring. replace (oy - hy - oy) with (- hy) by ring.
    rewrite ?Rabs_Ropp, (Rabs_right hx), (Rabs_right hy), (Rabs_left nx), (Rabs_left ny) by lra.
    split; [split; lra | ring].
Qed.

(** The row on the constant-velocity prediction: the other vehicle's box moves by [v]. *)
Theorem one_step_constant_velocity : forall nx ny d px py ax ay ox oy hx hy vx vy,
  nx * nx + ny * ny = 1 -> 0 <= d ->
  dot2 nx ny (px + ax) (py + ay) - (dot2 nx ny (ox + vx) (oy + vy) + Rabs nx * hx + Rabs ny * hy) >= d ->
  forall bx by_, in_box (ox + vx) (oy + vy) hx hy bx by_ ->
  d <= sqrt ((px + ax - bx) * (px + ax - bx) + (py + ay - by_) * (py + ay - by_)).
Proof.
  intros nx ny d px py ax ay ox oy hx hy vx vy Hn Hd Hrow.
  apply (row_guarantee nx ny (dot2 nx ny (ox + vx) (oy + vy) + Rabs nx * hx + Rabs ny * hy) d px py ax ay
           (in_box (ox + vx) (oy + vy) hx hy) Hn Hd); [|exact Hrow].
  intros bx by_ Hb. apply box_support. exact Hb.
Qed.

(** The row on the prediction tightened by the other's limits: for every motion [u] within [e] of the
    constant-velocity one, the next frame's box lies in the box with half-widths [h + e] about
    [o + v], so the tightened row guarantees the distance for all of them. *)
Theorem one_step_within_limits : forall nx ny d px py ax ay ox oy hx hy vx vy ex ey,
  nx * nx + ny * ny = 1 -> 0 <= d ->
  dot2 nx ny (px + ax) (py + ay)
    - (dot2 nx ny (ox + vx) (oy + vy) + Rabs nx * (hx + ex) + Rabs ny * (hy + ey)) >= d ->
  forall ux uy, Rabs (ux - vx) <= ex -> Rabs (uy - vy) <= ey ->
  forall bx by_, in_box (ox + ux) (oy + uy) hx hy bx by_ ->
  d <= sqrt ((px + ax - bx) * (px + ax - bx) + (py + ay - by_) * (py + ay - by_)).
Proof.
  intros nx ny d px py ax ay ox oy hx hy vx vy ex ey Hn Hd Hrow ux uy Hux Huy.
  apply (row_guarantee nx ny (dot2 nx ny (ox + vx) (oy + vy) + Rabs nx * (hx + ex) + Rabs ny * (hy + ey)) d
           px py ax ay (in_box (ox + ux) (oy + uy) hx hy) Hn Hd); [|exact Hrow].
  intros bx by_ [Hbx Hby]. apply box_support. split.
  - replace (bx - (ox + vx)) with ((bx - (ox + ux)) + (ux - vx)) by ring.
    eapply Rle_trans; [apply Rabs_triang|]. lra.
  - replace (by_ - (oy + vy)) with ((by_ - (oy + uy)) + (uy - vy)) by ring.
    eapply Rle_trans; [apply Rabs_triang|]. lra.
Qed.

(** ** The reduction to the Minkowski box, proved

    Ego box at reference point [p]: [[p_x - w_e/2, p_x + w_e/2] x [p_y - L_e, p_y]]; the other's at [q]:
    [[q_x - w_o/2, q_x + w_o/2] x [q_y - L_o, q_y]] (front centres, docs/qp_filter.md).  For points
    [e], [o] of the two boxes, [p - (e - o)] lies in the Minkowski box (centre
    [(q_x, q_y + (L_e - L_o)/2)], half-widths [((w_e + w_o)/2, (L_e + L_o)/2)]) and is at distance
    [|e - o|] from [p]; so a distance [>= d] from [p] to every point of the Minkowski box is a distance
    [>= d] between every pair of points of the two boxes. *)
Definition in_interval (lo hi t : R) : Prop := lo <= t <= hi.

Lemma minkowski_point : forall px py we le qx qy wo lo ex ey ox oy,
  in_interval (px - we / 2) (px + we / 2) ex -> in_interval (py - le) py ey ->
  in_interval (qx - wo / 2) (qx + wo / 2) ox -> in_interval (qy - lo) qy oy ->
  in_box qx (qy + (le - lo) / 2) ((we + wo) / 2) ((le + lo) / 2) (px - (ex - ox)) (py - (ey - oy)).
Proof.
  intros px py we le qx qy wo lo ex ey ox oy [He1 He2] [He3 He4] [Ho1 Ho2] [Ho3 Ho4].
  split; apply Rabs_le; lra.
Qed.

Theorem boxes_apart_within_limits : forall nx ny d px py ax ay we le qx qy wo lo vx vy ex ey,
  nx * nx + ny * ny = 1 -> 0 <= d ->
  dot2 nx ny (px + ax) (py + ay)
    - (dot2 nx ny (qx + vx) (qy + (le - lo) / 2 + vy)
       + Rabs nx * ((we + wo) / 2 + ex) + Rabs ny * ((le + lo) / 2 + ey)) >= d ->
  forall ux uy, Rabs (ux - vx) <= ex -> Rabs (uy - vy) <= ey ->
  forall e_x e_y o_x o_y,
  in_interval (px + ax - we / 2) (px + ax + we / 2) e_x -> in_interval (py + ay - le) (py + ay) e_y ->
  in_interval (qx + ux - wo / 2) (qx + ux + wo / 2) o_x -> in_interval (qy + uy - lo) (qy + uy) o_y ->
  d <= sqrt ((e_x - o_x) * (e_x - o_x) + (e_y - o_y) * (e_y - o_y)).
Proof.
  intros nx ny d px py ax ay we le qx qy wo lo vx vy ex ey Hn Hd Hrow ux uy Hux Huy e_x e_y o_x o_y He1 He2 Ho1 Ho2.
  pose proof (minkowski_point (px + ax) (py + ay) we le (qx + ux) (qy + uy) wo lo e_x e_y o_x o_y He1 He2 Ho1 Ho2)
    as Hb.
  replace (qy + uy + (le - lo) / 2) with (qy + (le - lo) / 2 + uy) in Hb by ring.
  pose proof (one_step_within_limits nx ny d px py ax ay qx (qy + (le - lo) / 2) ((we + wo) / 2) ((le + lo) / 2)
                vx vy ex ey Hn Hd Hrow ux uy Hux Huy _ _ Hb) as H.
  replace (px + ax - (px + ax - (e_x - o_x))) with (e_x - o_x) in H by ring.
  replace (py + ay - (py + ay - (e_y - o_y))) with (e_y - o_y) in H by ring.
  exact H.
Qed.

(** ** The tangent row, proved for its own offset

    The tangent row takes the projection [pi(r)] of a reference point [r] onto the box (coordinatewise
    clipping) and the normal [n = k (r - pi(r))], [k = 1/|r - pi(r)| > 0]; its bound is [c = n . pi(r)].
    That bound is valid ([n . b <= n . pi(r)] on the box: the projection property), so [row_guarantee]
    applies to the tangent row as it is built. *)
Definition clip (lo hi t : R) : R := Rmax lo (Rmin hi t).

Lemma clip_normal : forall lo hi r b, lo <= hi -> lo <= b <= hi ->
  (r - clip lo hi r) * (b - clip lo hi r) <= 0.
Proof.
  intros lo hi r b Hlh Hb. unfold clip, Rmin, Rmax.
  destruct (Rle_dec hi r); destruct (Rle_dec lo _); nra.
Qed.

Theorem tangent_bound_valid : forall ox oy hx hy rx ry k bx by_, 0 <= hx -> 0 <= hy -> 0 < k ->
  in_box ox oy hx hy bx by_ ->
  dot2 (k * (rx - clip (ox - hx) (ox + hx) rx)) (k * (ry - clip (oy - hy) (oy + hy) ry)) bx by_
  <= dot2 (k * (rx - clip (ox - hx) (ox + hx) rx)) (k * (ry - clip (oy - hy) (oy + hy) ry))
          (clip (ox - hx) (ox + hx) rx) (clip (oy - hy) (oy + hy) ry).
Proof.
  intros ox oy hx hy rx ry k bx by_ Hhx Hhy Hk [Hx Hy]. unfold dot2.
  assert (Bx : ox - hx <= bx <= ox + hx) by (revert Hx; unfold Rabs; destruct (Rcase_abs (bx - ox)); intros; lra).
  assert (By : oy - hy <= by_ <= oy + hy) by (revert Hy; unfold Rabs; destruct (Rcase_abs (by_ - oy)); intros; lra).
  pose proof (clip_normal (ox - hx) (ox + hx) rx bx ltac:(lra) Bx) as Cx.
  pose proof (clip_normal (oy - hy) (oy + hy) ry by_ ltac:(lra) By) as Cy.
  nra.
Qed.

(** The converse of [minkowski_point]: every point [b] of the Minkowski box comes from a pair of box
    points [e], [o] with [e - o = p - b] (split the offset in proportion to the widths), so the
    closest-point distance of the boxes is exactly the distance from [p] to the Minkowski box. *)
Lemma minkowski_point_converse : forall px py we le qx qy wo lo bx by_,
  0 < we + wo -> 0 < le + lo -> 0 <= we -> 0 <= wo -> 0 <= le -> 0 <= lo ->
  in_box qx (qy + (le - lo) / 2) ((we + wo) / 2) ((le + lo) / 2) bx by_ ->
  exists ex ey ox oy,
    in_interval (px - we / 2) (px + we / 2) ex /\ in_interval (py - le) py ey /\
    in_interval (qx - wo / 2) (qx + wo / 2) ox /\ in_interval (qy - lo) qy oy /\
    ex - ox = px - bx /\ ey - oy = py - by_.
Proof.
  intros px py we le qx qy wo lo bx by_ Hw Hl Hwe Hwo Hle Hlo [Hx Hy].
  assert (Bx : - ((we + wo) / 2) <= bx - qx <= (we + wo) / 2)
    by (revert Hx; unfold Rabs; destruct (Rcase_abs (bx - qx)); intros; lra).
  assert (By : - ((le + lo) / 2) <= by_ - (qy + (le - lo) / 2) <= (le + lo) / 2)
    by (revert Hy; unfold Rabs; destruct (Rcase_abs (by_ - (qy + (le - lo) / 2))); intros; lra).
  set (tx := (bx - qx) / (we + wo)). set (ty := (by_ - (qy + (le - lo) / 2)) / (le + lo)).
  assert (Tx : - / 2 <= tx <= / 2).
  { unfold tx. split; [apply (Rmult_le_reg_r (we + wo)) | apply (Rmult_le_reg_r (we + wo))]; try lra;
      unfold Rdiv; rewrite Rmult_assoc, Rinv_l by lra; lra. }
  assert (Ty : - / 2 <= ty <= / 2).
  { unfold ty. split; [apply (Rmult_le_reg_r (le + lo)) | apply (Rmult_le_reg_r (le + lo))]; try lra;
      unfold Rdiv; rewrite Rmult_assoc, Rinv_l by lra; lra. }
  exists (px - tx * we), (py - le / 2 - ty * le), (qx + tx * wo), (qy - lo / 2 + ty * lo).
  assert (Ex : tx * (we + wo) = bx - qx) by (unfold tx; field; lra).
  assert (Ey : ty * (le + lo) = by_ - (qy + (le - lo) / 2)) by (unfold ty; field; lra).
  unfold in_interval. repeat split; nra.
Qed.

(** The tangent row's offset is the support function: [n . pi(r) = n . o + |n_x| hx + |n_y| hy]. *)
Lemma clip_support_axis : forall o h r k, 0 <= h -> 0 < k ->
  k * (r - clip (o - h) (o + h) r) * clip (o - h) (o + h) r
  = k * (r - clip (o - h) (o + h) r) * o + Rabs (k * (r - clip (o - h) (o + h) r)) * h.
Proof.
  intros o h r k Hh Hk. unfold clip, Rmin, Rmax.
  destruct (Rle_dec (o + h) r) as [H1|H1].
  - destruct (Rle_dec (o - h) (o + h)) as [_|N]; [|lra].
    rewrite Rabs_right by nra. ring.
  - destruct (Rle_dec (o - h) r) as [H2|H2].
    + replace (r - r) with 0 by ring. rewrite Rmult_0_r, Rabs_R0. ring.
    + rewrite Rabs_left by nra. ring.
Qed.

Theorem tangent_offset_is_support : forall ox oy hx hy rx ry k, 0 <= hx -> 0 <= hy -> 0 < k ->
  let nx := k * (rx - clip (ox - hx) (ox + hx) rx) in
  let ny := k * (ry - clip (oy - hy) (oy + hy) ry) in
  dot2 nx ny (clip (ox - hx) (ox + hx) rx) (clip (oy - hy) (oy + hy) ry)
  = dot2 nx ny ox oy + Rabs nx * hx + Rabs ny * hy.
Proof.
  intros ox oy hx hy rx ry k Hx Hy Hk nx ny. unfold dot2, nx, ny.
  rewrite (clip_support_axis ox hx rx k Hx Hk), (clip_support_axis oy hy ry k Hy Hk). ring.
Qed.
