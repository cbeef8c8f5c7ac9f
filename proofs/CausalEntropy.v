(** * Theorem 7: the causal entropy is concave in the occupancy measure (proofs/causal_entropy_concave.md).

    [H mu = - sum_s sum_a mu(s, a) L (mu(s, a) / rho(s))], [rho(s) = sum_a mu(s, a)], is minus a sum of
    perspectives [persp L x y = x L (x / y)] of linear functions of [mu].  The perspective is positively
    homogeneous and subadditive (the log-sum inequality, from [L t <= t - 1]), hence jointly convex, so
    [H] is concave: for strictly positive entries ([causal_entropy_concave]) and on the whole cone with
    [0 L 0 = 0] ([causal_entropy0_concave]); the gap is a sum of conditional relative entropies
    ([concavity_gap_relative_entropy]).  [L] is any function with [L (x y) = L x + L y] and
    [L t <= t - 1] on the positive reals ([log_like]): these two properties characterise the natural
    logarithm, and they are all the proof uses, so the statements hold for [ln] (see below for why [ln]
    itself is not named).

    Written proof: proofs/causal_entropy_concave.md.  Numerical test:
    tests/proofs/test_causal_entropy.py::test_causal_entropy_is_concave_in_the_occupancy. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums.
Open Scope R_scope.

(** The logarithm, by the two properties the proof uses.  (The standard library's [ln] has them,
    [ln_mult] and [exp_ineq1_le], but its library proves them with classical logic, an axiom this
    project does not allow; and they characterise [ln]: [1 - 1/t <= L t <= t - 1] and additivity force
    [L = ln].) *)
Definition log_like (L : R -> R) : Prop :=
  (forall x y, 0 < x -> 0 < y -> L (x * y) = L x + L y) /\ (forall t, 0 < t -> L t <= t - 1).

Definition persp (L : R -> R) (x y : R) : R := x * L (x / y).

Definition causal_entropy (L : R -> R) (S A : nat) (mu : nat -> nat -> R) : R :=
  - sum S (fun s => sum A (fun a => persp L (mu s a) (sum A (mu s)))).

Lemma log_one : forall L, log_like L -> L 1 = 0.
Proof. intros L [Hm _]. pose proof (Hm 1 1 ltac:(lra) ltac:(lra)) as H. rewrite Rmult_1_l in H. lra. Qed.

Lemma log_div : forall L, log_like L -> forall x y, 0 < x -> 0 < y -> L (x / y) = L x - L y.
Proof.
  intros L HL x y Hx Hy. destruct HL as [Hm Hle].
  assert (Hinv : L (/ y) = - L y).
  { pose proof (Hm y (/ y) Hy (Rinv_0_lt_compat y Hy)) as H. rewrite Rinv_r in H by lra.
    rewrite (log_one L (conj Hm Hle)) in H. lra. }
  unfold Rdiv. rewrite Hm by (try apply Rinv_0_lt_compat; assumption). rewrite Hinv. ring.
Qed.

Lemma log_le_minus_one : forall L, log_like L -> forall t, 0 < t -> L t <= t - 1.
Proof. intros L [_ H]. exact H. Qed.

Lemma log_monotone : forall L, log_like L -> forall x y, 0 < x -> x <= y -> L x <= L y.
Proof.
  intros L HL x y Hx Hxy. assert (Hy : 0 < y) by lra.
  pose proof (log_le_minus_one L HL (x / y) ltac:(apply Rdiv_lt_0_compat; lra)) as H.
  rewrite (log_div L HL x y Hx Hy) in H.
  assert (x / y <= 1).
  { apply (Rmult_le_reg_r y); [exact Hy|]. unfold Rdiv. rewrite Rmult_assoc, Rinv_l by lra. lra. }
  lra.
Qed.

(** One term of the log-sum inequality: [x L (x/y) - x L (X/Y) >= x - y X / Y]. *)
Lemma log_sum_term : forall (L : R -> R), log_like L -> forall x y X Y, 0 < x -> 0 < y -> 0 < X -> 0 < Y ->
  x * L (x / y) - x * L (X / Y) >= x - y * X / Y.
Proof.
  intros L HL x y X Y Hx Hy HX HY.
  assert (Ht : 0 < y * X / (x * Y)) by (apply Rdiv_lt_0_compat; apply Rmult_lt_0_compat; assumption).
  pose proof (log_le_minus_one L HL _ Ht) as Hl.
  rewrite (log_div L HL), !(proj1 HL) in Hl by (try apply Rmult_lt_0_compat; assumption).
  rewrite !(log_div L HL) by assumption.
  assert (E : x * (y * X / (x * Y) - 1) = y * X / Y - x) by (field; lra).
  assert (x * (L y + L X - (L x + L Y)) <= x * (y * X / (x * Y) - 1))
    by (apply Rmult_le_compat_l; lra).
  lra.
Qed.

(** The log-sum inequality for two terms. *)
Theorem log_sum_two : forall (L : R -> R), log_like L -> forall x1 x2 y1 y2, 0 < x1 -> 0 < x2 -> 0 < y1 -> 0 < y2 ->
  (x1 + x2) * L ((x1 + x2) / (y1 + y2)) <= x1 * L (x1 / y1) + x2 * L (x2 / y2).
Proof.
  intros L HL x1 x2 y1 y2 H1 H2 H3 H4.
  pose proof (log_sum_term L HL x1 y1 (x1 + x2) (y1 + y2) H1 H3 ltac:(lra) ltac:(lra)) as A1.
  pose proof (log_sum_term L HL x2 y2 (x1 + x2) (y1 + y2) H2 H4 ltac:(lra) ltac:(lra)) as A2.
  assert (E : x1 - y1 * (x1 + x2) / (y1 + y2) + (x2 - y2 * (x1 + x2) / (y1 + y2)) = 0) by (field; lra).
  lra.
Qed.

Corollary persp_subadditive : forall (L : R -> R), log_like L -> forall x1 x2 y1 y2, 0 < x1 -> 0 < x2 -> 0 < y1 -> 0 < y2 ->
  persp L (x1 + x2) (y1 + y2) <= persp L x1 y1 + persp L x2 y2.
Proof. intros L HL. unfold persp. intros. apply (log_sum_two L HL); assumption. Qed.

Lemma persp_homogeneous : forall (L : R -> R), log_like L -> forall l x y, 0 < l -> 0 < y -> persp L (l * x) (l * y) = l * persp L x y.
Proof.
  intros L HL l x y Hl Hy. unfold persp. replace (l * x / (l * y)) with (x / y) by (field; lra). ring.
Qed.

(** Homogeneous and subadditive: jointly convex. *)
Theorem persp_convex : forall (L : R -> R), log_like L -> forall l x1 x2 y1 y2, 0 < l < 1 -> 0 < x1 -> 0 < x2 -> 0 < y1 -> 0 < y2 ->
  persp L (l * x1 + (1 - l) * x2) (l * y1 + (1 - l) * y2) <= l * persp L x1 y1 + (1 - l) * persp L x2 y2.
Proof.
  intros L HL l x1 x2 y1 y2 Hl H1 H2 H3 H4.
  rewrite <- (persp_homogeneous L HL l x1 y1), <- (persp_homogeneous L HL (1 - l) x2 y2) by lra.
  apply (persp_subadditive L HL); apply Rmult_lt_0_compat; lra.
Qed.

(** The theorem: [H] is concave on occupancies with positive entries. *)
Theorem causal_entropy_concave : forall (L : R -> R), log_like L -> forall S A (mu nu : nat -> nat -> R) (l : R),
  0 < l < 1 ->
  (forall s a, (s < S)%nat -> (a < A)%nat -> 0 < mu s a /\ 0 < nu s a) ->
  causal_entropy L S A (fun s a => l * mu s a + (1 - l) * nu s a)
    >= l * causal_entropy L S A mu + (1 - l) * causal_entropy L S A nu.
Proof.
  intros L HL S A mu nu l Hl Hpos. unfold causal_entropy.
  assert (Hle : sum S (fun s => sum A (fun a => persp L (l * mu s a + (1 - l) * nu s a)
                                                  (sum A (fun b => l * mu s b + (1 - l) * nu s b))))
             <= sum S (fun s => sum A (fun a => l * persp L (mu s a) (sum A (mu s))
                                               + (1 - l) * persp L (nu s a) (sum A (nu s))))).
  { apply sum_le. intros s Hs. apply sum_le. intros a Ha.
    rewrite sum_plus, !sum_scal_l.
    destruct (Hpos s a Hs Ha) as [Hm Hn].
    assert (Hrm : mu s a <= sum A (mu s))
      by (apply (sum_term_le A (mu s) a); [intros b Hb; destruct (Hpos s b Hs Hb); lra | exact Ha]).
    assert (Hrn : nu s a <= sum A (nu s))
      by (apply (sum_term_le A (nu s) a); [intros b Hb; destruct (Hpos s b Hs Hb); lra | exact Ha]).
    apply (persp_convex L HL); lra. }
  assert (Hsplit : sum S (fun s => sum A (fun a => l * persp L (mu s a) (sum A (mu s))
                                                  + (1 - l) * persp L (nu s a) (sum A (nu s))))
                 = l * sum S (fun s => sum A (fun a => persp L (mu s a) (sum A (mu s))))
                   + (1 - l) * sum S (fun s => sum A (fun a => persp L (nu s a) (sum A (nu s))))).
  { rewrite <- !sum_scal_l, <- sum_plus. apply sum_ext. intros s _.
    rewrite <- !sum_scal_l, <- sum_plus. reflexivity. }
  lra.
Qed.

(** ** On the whole cone: zero entries, with [0 log 0 = 0] *)

Definition persp0 (L : R -> R) (x y : R) : R := if Rlt_dec 0 x then x * L (x / y) else 0.

Definition causal_entropy0 (L : R -> R) (S A : nat) (mu : nat -> nat -> R) : R :=
  - sum S (fun s => sum A (fun a => persp0 L (mu s a) (sum A (mu s)))).

(** Only the pair's own first entry can vanish: [0 < x], a bigger second entry lowers [persp]. *)
Lemma persp_antitone : forall (L : R -> R), log_like L -> forall x y y', 0 < x -> 0 < y -> y <= y' -> persp L x y' <= persp L x y.
Proof.
  intros L HL x y y' Hx Hy Hyy. unfold persp. apply Rmult_le_compat_l; [lra|].
  apply (log_monotone L HL); [apply Rdiv_lt_0_compat; lra|]. unfold Rdiv. apply Rmult_le_compat_l; [lra|].
  apply Rinv_le_contravar; lra.
Qed.

Theorem persp0_convex : forall (L : R -> R), log_like L -> forall l x1 x2 y1 y2, 0 < l < 1 -> 0 <= x1 <= y1 -> 0 <= x2 <= y2 ->
  persp0 L (l * x1 + (1 - l) * x2) (l * y1 + (1 - l) * y2) <= l * persp0 L x1 y1 + (1 - l) * persp0 L x2 y2.
Proof.
  intros L HL l x1 x2 y1 y2 Hl H1 H2. unfold persp0.
  destruct (Rlt_dec 0 x1) as [P1|P1]; destruct (Rlt_dec 0 x2) as [P2|P2].
  - destruct (Rlt_dec 0 (l * x1 + (1 - l) * x2)) as [_|N]; [|exfalso; nra].
    apply (persp_convex L HL l x1 x2 y1 y2); lra.
  - assert (x2 = 0) by lra. subst x2.
    destruct (Rlt_dec 0 (l * x1 + (1 - l) * 0)) as [_|N]; [|exfalso; nra].
    replace (l * x1 + (1 - l) * 0) with (l * x1) by ring.
    pose proof (persp_antitone L HL (l * x1) (l * y1) (l * y1 + (1 - l) * y2)) as A.
    pose proof (persp_homogeneous L HL l x1 y1 ltac:(lra) ltac:(lra)) as Hh. unfold persp in A, Hh.
    assert (l * x1 * L (l * x1 / (l * y1 + (1 - l) * y2)) <= l * x1 * L (l * x1 / (l * y1)))
      by (apply A; nra). lra.
  - assert (x1 = 0) by lra. subst x1.
    destruct (Rlt_dec 0 (l * 0 + (1 - l) * x2)) as [_|N]; [|exfalso; nra].
    replace (l * 0 + (1 - l) * x2) with ((1 - l) * x2) by ring.
    pose proof (persp_antitone L HL ((1 - l) * x2) ((1 - l) * y2) (l * y1 + (1 - l) * y2)) as A.
    pose proof (persp_homogeneous L HL (1 - l) x2 y2 ltac:(lra) ltac:(lra)) as Hh. unfold persp in A, Hh.
    assert ((1 - l) * x2 * L ((1 - l) * x2 / (l * y1 + (1 - l) * y2))
            <= (1 - l) * x2 * L ((1 - l) * x2 / ((1 - l) * y2))) by (apply A; nra). lra.
  - assert (x1 = 0) by lra. assert (x2 = 0) by lra. subst x1 x2.
    destruct (Rlt_dec 0 (l * 0 + (1 - l) * 0)) as [N|_]; [exfalso; lra | lra].
Qed.

(** The theorem on the whole cone [mu, nu >= 0] (the flow polytope included). *)
Theorem causal_entropy0_concave : forall (L : R -> R), log_like L -> forall S A (mu nu : nat -> nat -> R) (l : R),
  0 < l < 1 ->
  (forall s a, (s < S)%nat -> (a < A)%nat -> 0 <= mu s a /\ 0 <= nu s a) ->
  causal_entropy0 L S A (fun s a => l * mu s a + (1 - l) * nu s a)
    >= l * causal_entropy0 L S A mu + (1 - l) * causal_entropy0 L S A nu.
Proof.
  intros L HL S A mu nu l Hl Hnn. unfold causal_entropy0.
  assert (Hle : sum S (fun s => sum A (fun a => persp0 L (l * mu s a + (1 - l) * nu s a)
                                                  (sum A (fun b => l * mu s b + (1 - l) * nu s b))))
             <= sum S (fun s => sum A (fun a => l * persp0 L (mu s a) (sum A (mu s))
                                               + (1 - l) * persp0 L (nu s a) (sum A (nu s))))).
  { apply sum_le. intros s Hs. apply sum_le. intros a Ha.
    rewrite sum_plus, !sum_scal_l.
    destruct (Hnn s a Hs Ha) as [Hm Hn].
    assert (Hrm : mu s a <= sum A (mu s))
      by (apply (sum_term_le A (mu s) a); [intros b Hb; destruct (Hnn s b Hs Hb); lra | exact Ha]).
    assert (Hrn : nu s a <= sum A (nu s))
      by (apply (sum_term_le A (nu s) a); [intros b Hb; destruct (Hnn s b Hs Hb); lra | exact Ha]).
    apply (persp0_convex L HL); lra. }
  assert (Hsplit : sum S (fun s => sum A (fun a => l * persp0 L (mu s a) (sum A (mu s))
                                                  + (1 - l) * persp0 L (nu s a) (sum A (nu s))))
                 = l * sum S (fun s => sum A (fun a => persp0 L (mu s a) (sum A (mu s))))
                   + (1 - l) * sum S (fun s => sum A (fun a => persp0 L (nu s a) (sum A (nu s))))).
  { rewrite <- !sum_scal_l, <- sum_plus. apply sum_ext. intros s _.
    rewrite <- !sum_scal_l, <- sum_plus. reflexivity. }
  lra.
Qed.

(** ** The relative-entropy form of the concavity gap (positive entries)

    [H(m) - l H(mu) - (1 - l) H(nu) = l sum mu L (pi_mu / pi_m) + (1 - l) sum nu L (pi_nu / pi_m)],
    [m = l mu + (1 - l) nu], [pi_x(a|s) = x(s, a) / sum_a' x(s, a')]: the gap is the occupancy-weighted
    conditional relative entropy of each policy to the mixture's. *)
Definition cond (A : nat) (mu : nat -> nat -> R) (s a : nat) : R := mu s a / sum A (mu s).

Lemma sum_double_combination : forall S A (f g h : nat -> nat -> R) (l : R),
  sum S (fun s => sum A (fun a => - f s a + l * g s a + (1 - l) * h s a))
  = - sum S (fun s => sum A (f s)) + l * sum S (fun s => sum A (g s)) + (1 - l) * sum S (fun s => sum A (h s)).
Proof.
  intros. rewrite <- !sum_scal_l, <- sum_opp, <- !sum_plus. apply sum_ext. intros s _.
  rewrite <- !sum_scal_l, <- sum_opp, <- !sum_plus. reflexivity.
Qed.

Theorem concavity_gap_relative_entropy : forall (L : R -> R), log_like L -> forall S A (mu nu : nat -> nat -> R) (l : R),
  0 < l < 1 ->
  (forall s a, (s < S)%nat -> (a < A)%nat -> 0 < mu s a /\ 0 < nu s a) ->
  let m := fun s a => l * mu s a + (1 - l) * nu s a in
  causal_entropy L S A m - l * causal_entropy L S A mu - (1 - l) * causal_entropy L S A nu
  = l * sum S (fun s => sum A (fun a => mu s a * L (cond A mu s a / cond A m s a)))
    + (1 - l) * sum S (fun s => sum A (fun a => nu s a * L (cond A nu s a / cond A m s a))).
Proof.
  intros L HL S A mu nu l Hl Hpos m. unfold causal_entropy.
  assert (Hpt : forall s a, (s < S)%nat -> (a < A)%nat ->
    - persp L (m s a) (sum A (m s)) + l * persp L (mu s a) (sum A (mu s)) + (1 - l) * persp L (nu s a) (sum A (nu s))
    = l * (mu s a * L (cond A mu s a / cond A m s a)) + (1 - l) * (nu s a * L (cond A nu s a / cond A m s a))).
  { intros s a Hs Ha. destruct (Hpos s a Hs Ha) as [Hm Hn].
    assert (Rm : 0 < sum A (mu s)).
    { eapply Rlt_le_trans; [exact Hm|]. apply (sum_term_le A (mu s) a); [|exact Ha].
      intros b Hb. destruct (Hpos s b Hs Hb). lra. }
    assert (Rn : 0 < sum A (nu s)).
    { eapply Rlt_le_trans; [exact Hn|]. apply (sum_term_le A (nu s) a); [|exact Ha].
      intros b Hb. destruct (Hpos s b Hs Hb). lra. }
    assert (Mm : 0 < m s a) by (unfold m; nra).
    assert (Rmm : 0 < sum A (m s)).
    { eapply Rlt_le_trans; [exact Mm|]. apply (sum_term_le A (m s) a); [|exact Ha].
      intros b Hb. destruct (Hpos s b Hs Hb). unfold m. nra. }
    unfold cond, persp. rewrite !(log_div L HL (_ / _) (_ / _)) by (apply Rdiv_lt_0_compat; assumption).
    set (L1 := L (m s a / sum A (m s))). set (L2 := L (mu s a / sum A (mu s))).
    set (L3 := L (nu s a / sum A (nu s))). change (m s a) with (l * mu s a + (1 - l) * nu s a). ring. }
  transitivity (sum S (fun s => sum A (fun a =>
    - persp L (m s a) (sum A (m s)) + l * persp L (mu s a) (sum A (mu s)) + (1 - l) * persp L (nu s a) (sum A (nu s))))).
  - rewrite sum_double_combination. ring.
  - rewrite <- !sum_scal_l, <- sum_plus. apply sum_ext. intros s Hs.
    rewrite <- !sum_scal_l, <- sum_plus. apply sum_ext. intros a Ha. apply Hpt; assumption.
Qed.

(** Gibbs' inequality: the relative entropy of two positive vectors of equal mass is [>= 0]. *)
Lemma gibbs : forall (L : R -> R), log_like L -> forall A (p q : nat -> R),
  (forall a, (a < A)%nat -> 0 < p a /\ 0 < q a) -> sum A p = sum A q ->
  0 <= sum A (fun a => p a * L (p a / q a)).
Proof.
  intros L HL A p q Hpos Hmass.
  apply Rle_trans with (sum A (fun a => p a - q a)); [rewrite sum_minus; lra|].
  apply sum_le. intros a Ha. destruct (Hpos a Ha) as [Hp Hq].
  pose proof (log_le_minus_one L HL (q a / p a) ltac:(apply Rdiv_lt_0_compat; lra)) as H.
  rewrite (log_div L HL) in H by lra. rewrite (log_div L HL) by lra.
  assert (E : p a * (q a / p a - 1) = q a - p a) by (field; lra).
  assert (p a * (L (q a) - L (p a)) <= p a * (q a / p a - 1)) by (apply Rmult_le_compat_l; lra).
  lra.
Qed.

(** So each state's term of the gap in [concavity_gap_relative_entropy] is [rho(s)] times a relative
    entropy of the two conditionals, which is [>= 0]. *)
Corollary gap_term_nonneg : forall (L : R -> R), log_like L -> forall A (mu m : nat -> nat -> R) s,
  (forall a, (a < A)%nat -> 0 < mu s a /\ 0 < m s a) ->
  0 <= sum A (fun a => mu s a * L (cond A mu s a / cond A m s a)).
Proof.
  intros L HL A mu m s Hpos.
  destruct A as [|A']; [simpl; lra|].
  assert (Rm : 0 < sum (S A') (mu s)).
  { eapply Rlt_le_trans; [apply (proj1 (Hpos 0%nat ltac:(lia)))|].
    apply (sum_term_le (S A') (mu s) 0%nat); [intros b Hb; destruct (Hpos b Hb); lra | lia]. }
  assert (Rmm : 0 < sum (S A') (m s)).
  { eapply Rlt_le_trans; [apply (proj2 (Hpos 0%nat ltac:(lia)))|].
    apply (sum_term_le (S A') (m s) 0%nat); [intros b Hb; destruct (Hpos b Hb); lra | lia]. }
  assert (Hone : forall x, 0 < sum (S A') (x s) -> sum (S A') (cond (S A') x s) = 1).
  { intros x Hx. unfold cond. unfold Rdiv. rewrite sum_scal_r. field. lra. }
  apply Rle_trans with (sum (S A') (mu s) * sum (S A') (fun a => cond (S A') mu s a * L (cond (S A') mu s a / cond (S A') m s a))).
  - apply Rmult_le_pos; [lra|]. apply (gibbs L HL).
    + intros a Ha. destruct (Hpos a Ha). unfold cond. split; apply Rdiv_lt_0_compat; assumption.
    + rewrite !Hone by assumption. reflexivity.
  - right. rewrite <- sum_scal_l. apply sum_ext. intros a _. set (Lx := L _). unfold cond. field. lra.
Qed.
