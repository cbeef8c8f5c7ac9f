(** * Theorem 3b: the feature-expectation bound (thesis eqs. 3.30-3.31, Abbeel and Ng).

    If the value is [w . v(pi)] (eq. 3.29) with [||w||_2 <= 1], and the feature expectations satisfy
    [||v(pi_exp) - v(pi)||_2 <= eps] (eq. 3.30), then the values differ by at most [eps] (eq. 3.31),
    by the Cauchy-Schwarz inequality, which is proved here for finite sums.  The thesis assumes
    [||w||_1 <= 1] (section 3.2.1), which implies [||w||_2 <= 1]: see [feature_expectation_bound_l1].

    Written proof: proofs/feature_expectation_bound.md.  Numerical test:
    tests/imitation/test_bounds.py::test_feature_expectation_bound. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums.
Open Scope R_scope.

Lemma dot_self_nonneg : forall n v, 0 <= dot n v v.
Proof. intros n v. apply sum_nonneg. intros. apply Rle_0_sqr. Qed.

(** The step of Lagrange's identity: [sum_i (a_i y - x b_i)^2] expanded. *)
Lemma sum_sq_expand : forall n (a b : nat -> R) (x y : R),
  sum n (fun i => (a i * y - x * b i) * (a i * y - x * b i))
  = dot n a a * (y * y) - 2 * (x * y) * dot n a b + (x * x) * dot n b b.
Proof.
  intros n a b x y. unfold dot.
  rewrite <- sum_scal_r, <- !sum_scal_l, <- sum_minus, <- sum_plus.
  apply sum_ext. intros. ring.
Qed.

(** Cauchy-Schwarz, squared form: [(a . b)^2 <= (a . a) (b . b)]. *)
Theorem cauchy_schwarz_sq : forall n (a b : nat -> R),
  dot n a b * dot n a b <= dot n a a * dot n b b.
Proof.
  induction n as [|n IH]; intros a b.
  - unfold dot. simpl. lra.
  - assert (Hs : 0 <= sum n (fun i => (a i * b n - a n * b i) * (a i * b n - a n * b i))).
    { apply sum_nonneg. intros. apply Rle_0_sqr. }
    rewrite sum_sq_expand in Hs. specialize (IH a b).
    unfold dot in *. simpl.
    set (A := sum n (fun i => a i * a i)) in *. set (B := sum n (fun i => b i * b i)) in *.
    set (C := sum n (fun i => a i * b i)) in *.
    assert (0 <= (A * B - C * C) + (A * (b n * b n) - 2 * (a n * b n) * C + (a n * a n) * B)) by lra.
    nra.
Qed.

(** Cauchy-Schwarz: [|a . b| <= ||a||_2 ||b||_2]. *)
Theorem cauchy_schwarz : forall n (a b : nat -> R), Rabs (dot n a b) <= norm2 n a * norm2 n b.
Proof.
  intros n a b. unfold norm2. rewrite <- sqrt_mult by apply dot_self_nonneg.
  rewrite <- sqrt_Rsqr_abs. apply sqrt_le_1_alt. unfold Rsqr. apply cauchy_schwarz_sq.
Qed.

(** Eq. 3.31 as printed: [||w||_2 <= 1] and [||v_exp - v||_2 <= eps] give [|w . v_exp - w . v| <= eps]. *)
Theorem feature_expectation_bound : forall k (w v_exp v : nat -> R) (eps : R),
  norm2 k w <= 1 -> norm2 k (vsub v_exp v) <= eps ->
  Rabs (dot k w v_exp - dot k w v) <= eps.
Proof.
  intros k w v_exp v eps Hw Hv. rewrite <- dot_sub_r.
  eapply Rle_trans; [apply cauchy_schwarz|].
  assert (0 <= norm2 k w) by (unfold norm2; apply sqrt_pos).
  assert (0 <= norm2 k (vsub v_exp v)) by (unfold norm2; apply sqrt_pos).
  nra.
Qed.

(** [||w||_2 <= ||w||_1]. *)
Lemma norm2_le_norm1 : forall n w, norm2 n w <= norm1 n w.
Proof.
  intros n w.
  assert (Hsq : dot n w w <= norm1 n w * norm1 n w).
  { induction n as [|n IH].
    - unfold dot, norm1. simpl. lra.
    - unfold dot, norm1 in *. simpl.
      assert (0 <= sum n (fun i => Rabs (w i))) by (apply sum_nonneg; intros; apply Rabs_pos).
      assert (0 <= Rabs (w n)) by apply Rabs_pos.
      assert (w n * w n = Rabs (w n) * Rabs (w n)) by (rewrite <- Rabs_mult, Rabs_right; [ring|];
        apply Rle_ge; apply Rle_0_sqr).
      nra. }
  unfold norm2. rewrite <- (sqrt_square (norm1 n w)) by apply norm1_nonneg.
  apply sqrt_le_1_alt. exact Hsq.
Qed.

(** With the thesis's own assumption [||w||_1 <= 1] (section 3.2.1). *)
Theorem feature_expectation_bound_l1 : forall k (w v_exp v : nat -> R) (eps : R),
  norm1 k w <= 1 -> norm2 k (vsub v_exp v) <= eps ->
  Rabs (dot k w v_exp - dot k w v) <= eps.
Proof.
  intros k w v_exp v eps Hw Hv. apply feature_expectation_bound; [|exact Hv].
  eapply Rle_trans; [apply norm2_le_norm1 | exact Hw].
Qed.
