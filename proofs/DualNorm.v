(** * Theorem 1: the dual norm of the l_inf norm is the l1 norm (thesis eq. 4.8).

    Written proof: proofs/dual_norm.md.  Numerical test:
    tests/imitation/test_bounds.py::test_dual_norm_identity. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums.
Open Scope R_scope.

(** Upper bound: [w . beta <= ||beta||_1] whenever [||w||_inf <= 1]. *)
Theorem dual_norm_upper : forall n (w beta : nat -> R),
  in_linf_ball n w -> dot n w beta <= norm1 n beta.
Proof.
  intros n w beta Hw. unfold dot, norm1. apply sum_le. intros i Hi.
  eapply Rle_trans; [apply RRle_abs|]. rewrite Rabs_mult.
  specialize (Hw i Hi). assert (0 <= Rabs (beta i)) by apply Rabs_pos.
  replace (Rabs (beta i)) with (1 * Rabs (beta i)) at 2 by ring.
  apply Rmult_le_compat_r; assumption.
Qed.

(** The same bound for the absolute value: the ball is symmetric, so [|w . beta| <= ||beta||_1]. *)
Theorem dual_norm_upper_abs : forall n (w beta : nat -> R),
  in_linf_ball n w -> Rabs (dot n w beta) <= norm1 n beta.
Proof.
  intros n w beta Hw. unfold Rabs at 1. destruct (Rcase_abs (dot n w beta)).
  - assert (Hm : in_linf_ball n (fun i => - w i)).
    { intros i Hi. rewrite Rabs_Ropp. apply Hw. exact Hi. }
    pose proof (dual_norm_upper n _ beta Hm) as H.
    unfold dot in *. rewrite <- sum_opp.
    replace (sum n (fun i => - (w i * beta i))) with (sum n (fun i => - w i * beta i)).
    + exact H.
    + apply sum_ext. intros. ring.
  - apply dual_norm_upper. exact Hw.
Qed.

(** Equality at [w = sign(beta)], which lies in the ball. *)
Theorem dual_norm_attained : forall n (beta : nat -> R),
  in_linf_ball n (fun i => sgn (beta i)) /\ dot n (fun i => sgn (beta i)) beta = norm1 n beta.
Proof.
  intros n beta. split.
  - intros i _. apply sgn_abs_le_1.
  - unfold dot, norm1. apply sum_ext. intros i _. apply sgn_mul_self.
Qed.

(** The supremum itself (eq. 4.8): [sup { w . beta | ||w||_inf <= 1 } = ||beta||_1],
    as a least upper bound in the sense of the standard library's [is_lub]. *)
Theorem dual_norm_sup : forall n (beta : nat -> R),
  is_lub (fun y => exists w, in_linf_ball n w /\ y = dot n w beta) (norm1 n beta).
Proof.
  intros n beta. split.
  - intros y [w [Hw ->]]. apply dual_norm_upper. exact Hw.
  - intros b Hb. apply Hb. exists (fun i => sgn (beta i)).
    destruct (dual_norm_attained n beta) as [Hin Heq]. split; [exact Hin | symmetry; exact Heq].
Qed.

(** The supremum with the absolute value (thesis, between eqs. 4.6 and 4.7: "the absolute value can be
    removed without affecting the optimal value") is the same number. *)
Theorem dual_norm_sup_abs : forall n (beta : nat -> R),
  is_lub (fun y => exists w, in_linf_ball n w /\ y = Rabs (dot n w beta)) (norm1 n beta).
Proof.
  intros n beta. split.
  - intros y [w [Hw ->]]. apply dual_norm_upper_abs. exact Hw.
  - intros b Hb. apply Hb. exists (fun i => sgn (beta i)).
    destruct (dual_norm_attained n beta) as [Hin Heq]. split; [exact Hin|].
    rewrite Heq. symmetry. apply Rabs_right. apply Rle_ge. apply norm1_nonneg.
Qed.
